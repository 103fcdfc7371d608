"""Strategies compared in the report (issue 28): each arm (a plugin's parameter
points apart) its own colour and label in every figure, never a built-in's,
and a comparison table paired by run where the seeds match."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from test_verdicts import row  # noqa: E402

from subcdm.orchestrator.reports import figures  # noqa: E402
from subcdm.orchestrator.reports.comparison import (comparison_markdown, pair_summary,  # noqa: E402
                                                    paired)


def plugin_row(k, black, seed, **kw):
    r = row("quorum", black, seed, **kw)
    r["config"]["strategy_params"] = {"quorum": {"k": k}}
    r["key"] += f"-k{k}"
    return r


def drawn(fig_fn, rows, monkeypatch, tmp_path, **kw):
    """The figure fig_fn draws (kept open), its axes' lines as (label, colour)."""
    kept = []
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    fig_fn(rows, str(tmp_path / "f.png"), **kw)
    [fig] = kept
    out = [(l.get_label(), matplotlib.colors.to_hex(l.get_color()))
           for ax in fig.axes for l in ax.get_lines() if not l.get_label().startswith("_")]
    plt.figure(fig.number)
    matplotlib.pyplot.close("all")
    return out


def test_every_arm_has_its_own_colour_and_label_in_the_figures(monkeypatch, tmp_path):
    rows = [row("leader", b, s) for b in (0.40, 0.44) for s in range(4)]
    rows += [plugin_row(k, b, s) for k in (2, 3) for b in (0.40, 0.44) for s in range(4)]
    colours = figures.use_colours(rows)
    for fig_fn, kw in ((figures.fig_accuracy, {}),
                       (figures.fig_bands, {"field": "dm_robots_steady", "ylabel": "y",
                                            "title": "t"})):
        drawn_lines = drawn(fig_fn, rows, monkeypatch, tmp_path, **kw)
        # the accuracy figure's lower panel: each arm's wrong and undecided shares
        # apart, in the arm's own colour
        lines = [(l, c) for l, c in drawn_lines if ": " not in l]
        labels = [l for l, _ in lines]
        assert labels == ["leader-based", "quorum k=2", "quorum k=3"], labels
        by_label = dict(lines)
        if fig_fn is figures.fig_accuracy:
            shares = [(l, c) for l, c in drawn_lines if ": " in l]
            assert shares == [(f"{arm}: {what}", by_label[arm]) for arm in labels
                              for what in ("wrong", "undecided at the cap")], shares
        # three colours, the built-in's its own, the plugin's points none of the built-ins'
        assert len(set(by_label.values())) == 3
        assert by_label["leader-based"] == matplotlib.colors.to_hex("tab:blue")
        builtin = {matplotlib.colors.to_hex(c) for c in figures.COLOURS.values()}
        assert by_label["quorum k=2"] not in builtin and by_label["quorum k=3"] not in builtin
        assert by_label["quorum k=2"] == matplotlib.colors.to_hex(colours["quorum k=2"])


def test_the_box_figures_keep_the_arms_apart(monkeypatch, tmp_path):
    rows = [row("distributed", 0.44, s, scenario=sc) for s in range(3)
            for sc in ("baseline", "noise-20")]
    rows += [plugin_row(k, 0.44, s, scenario=sc) for k in (2, 10) for s in range(3)
             for sc in ("baseline", "noise-20")]
    figures.use_colours(rows)
    labels = [l for l, _ in drawn(figures.fig_disturbance, rows, monkeypatch, tmp_path)]
    assert labels == ["distributed", "quorum k=2", "quorum k=10"], labels


def test_the_comparison_pairs_runs_by_seed_and_counts_them():
    a = [plugin_row(2, 0.44, s, correct=s != 0, dm=40.0, time_s=200.0) for s in range(6)]
    b = [row("leader", 0.44, s, correct=s not in (1, 2), dm=50.0, time_s=300.0)
         for s in range(6)]
    p = pair_summary(paired(a, b))
    assert (p["pairs"], p["both"], p["only_first"], p["only_second"], p["neither"]) == \
        (6, 3, 2, 1, 0)
    assert p["dm_robots_diff"].startswith("-10.0") and p["decision_time_diff"].startswith("-100")
    md = "\n".join(comparison_markdown(a + b))
    assert "| quorum k=2 | 6 | 83 % (5/6) | 1 | 0 | 40 [40, 40] | 200 [200, 200] |" in md
    assert "| leader-based | 6 | 67 % (4/6) | 2 | 0 |" in md
    assert "| leader-based vs quorum k=2 | 6 | 3 | 1 | 2 | 0 |" in md


def test_the_comparison_pairs_nothing_that_differs_and_needs_two_arms():
    """Controls: another seed, floor or scenario is no pair; one arm is no table."""
    a = [plugin_row(2, 0.44, s) for s in range(3)]
    assert paired(a, [row("leader", 0.44, s + 10) for s in range(3)]) == []
    assert paired(a, [row("leader", 0.40, s) for s in range(3)]) == []
    assert paired(a, [row("leader", 0.44, s, scenario="noise-20") for s in range(3)]) == []
    md = comparison_markdown(a + [row("leader", 0.44, s + 10) for s in range(3)])
    assert any("nothing is paired" in line for line in md)
    assert comparison_markdown(a) == []
    # fixed-s runs are not compared (their s is not the strategy's own)
    assert comparison_markdown(a + [row("leader", 0.44, s, fixed_s=3) for s in range(3)]) == []


@pytest.mark.parametrize("undecided", [True])
def test_an_undecided_run_counts_at_its_cap_in_the_paired_time(undecided):
    a = [row("leader", 0.44, 0, time_s=None)]
    b = [row("distributed", 0.44, 0, time_s=500.0)]
    p = pair_summary(paired(a, b))
    assert p["decision_time_diff"].startswith("1000")     # the 1500 s cap minus 500 s
    assert (p["only_first"], p["only_second"], p["neither"]) == (0, 1, 0)


def test_the_accuracy_figure_shows_wrong_and_undecided_runs_apart(monkeypatch, tmp_path):
    """Issue 30: a run undecided at the cap is not a wrong one; the accuracy
    figure's lower panel gives each share apart, per black fraction."""
    rows = [row("leader", 0.40, 0, correct=False), row("leader", 0.40, 1, time_s=None),
            row("leader", 0.40, 2), row("leader", 0.40, 3)]
    rows += [row("leader", 0.44, s) for s in range(4)]
    kept = []
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    figures.fig_accuracy(rows, str(tmp_path / "a.png"))
    [fig] = kept
    ys = {l.get_label(): list(l.get_ydata()) for ax in fig.axes for l in ax.get_lines()
          if not l.get_label().startswith("_")}
    matplotlib.pyplot.close("all")
    assert ys["leader-based"] == [0.5, 1.0]
    assert ys["leader-based: wrong"] == [0.25, 0.0]
    assert ys["leader-based: undecided at the cap"] == [0.25, 0.0]
