"""One config pipeline (core/config.layered): the command line
(orchestrator/cli/run_flags.config_from_args), the API (subcdm.config) and
sweeps (orchestrator/experiments/sweep_spec.config_for) layer profile, file,
scenario and settings through it, so the same layers give the same Config and
the same bad input the same error (naming the key and the file; exit 2 on the
command line).

A sweep has no config-file layer: its TOML holds settings (a value may be a
list), which stand above the scenario as every setting does. So the sweep is
fed the file's keys in its own TOML, and the file here sets no key the
scenario sets (where they overlap, a config file yields to the scenario and
a sweep file does not: docs/sweeps.md).
"""
from __future__ import annotations

import os

import pytest

import subcdm
from subcdm.core.config import Config, ConfigError, layered, to_dict
from subcdm.orchestrator.cli import build_parser, config_from_args, main as cli_main
from subcdm.orchestrator.experiments.scenarios import path_of
from subcdm.orchestrator.experiments.sweep_spec import config_for, expand, load_spec

PLUGINS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "plugins")
QUORUM = "quorum_strategy:Quorum"

FILE = "robots = 30\nmax_time = 200\n[leader]\nk = 3\n[arena]\nsize = 6.0\n[decision]\nhold_s = 20.0\n"
# the settings every entry point can take (run's and simulate's flags)
SETTINGS = {"strategy": "leader", "black": 0.4, "robots": 25, "max_time": 120.0}
SEED = 3


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


# ---------------------------------------------------------------- the three entry points

def via_cli(file=None, scenario=None, profile=None, settings=(), seed=None):
    argv = ["simulate"]
    if file:
        argv += ["--config", file]
    if scenario:
        argv += ["--scenario", scenario]
    if profile:
        argv += ["--profile", profile]
    flags = dict(settings)
    if seed is not None:
        flags["seed"] = seed
    for key, value in flags.items():
        argv += [f"--{key.replace('_', '-')}", str(value)]
    return config_from_args(build_parser().parse_args(argv))


def via_api(file=None, scenario=None, profile=None, settings=(), seed=None):
    settings = dict(settings)
    return subcdm.config(settings.pop("strategy", None), settings.pop("black", None), seed,
                         config=file, scenario=scenario, profile=profile, **settings)


def via_sweep(file=None, scenario=None, profile=None, settings=(), seed=None, tmp_path=None):
    """`subcdm sweep [FILE] --scenario S --profile P --strategy ... --seeds N`:
    the file is the sweep's TOML (its keys are settings)."""
    flags = {k: str(v) for k, v in dict(settings).items()}
    if scenario:
        flags["scenario"] = scenario
    if profile:
        flags["profile"] = profile
    spec = load_spec(file, flags, {"seeds": str(seed if seed is not None else 7)})
    [task] = expand(spec)
    return config_for(task)


ENTRIES = {"cli": via_cli, "api": via_api, "sweep": via_sweep}
# what each entry point calls its settings layer in an error
SETTINGS_LABEL = {"cli": "command line", "api": "subcdm settings", "sweep": "command line"}


def all_three(**layers):
    return {name: entry(**layers) for name, entry in ENTRIES.items()}


def errors_of(**layers):
    """The ConfigError text of each entry point, its settings label put as the
    command line's (the only part that differs by entry point)."""
    out = {}
    for name, entry in ENTRIES.items():
        with pytest.raises(ConfigError) as err:
            entry(**layers)
        out[name] = str(err.value).replace(SETTINGS_LABEL[name], "command line")
    return out


# ----------------------------------------------------------------------- same Config

@pytest.mark.parametrize("scenario", [None, "noise-20", "comm-reduced"])
@pytest.mark.parametrize("profile", [None, "reference-code"])
@pytest.mark.parametrize("with_file", [False, True])
def test_the_same_layers_give_the_same_config_through_all_three(tmp_path, scenario, profile,
                                                                  with_file):
    file = write(tmp_path, "run.toml", FILE) if with_file else None
    got = all_three(file=file, scenario=scenario, profile=profile, settings=SETTINGS, seed=SEED)
    want = layered(file, path_of(scenario) if scenario else None,
                   [({**SETTINGS, "seed": SEED, **({"profile": profile} if profile else {})},
                     "command line")])
    for name, cfg in got.items():
        assert to_dict(cfg) == to_dict(want), name
    # and the layers did their work (so equal is not equal defaults)
    assert (want.strategy, want.black, want.robots, want.seed, want.max_time) == \
        ("leader", 0.4, 25, 3, 120.0)
    assert want.profile == (profile or "paper")
    assert want.controller.leader.n_op == (11 if profile else 10)
    assert want.controller.leader.k == (3 if with_file else 2)
    assert want.arena.size == (6.0 if with_file else 8.0)
    assert want.noise.ground == (0.2 if scenario == "noise-20" else 0.0)
    assert want.comm.drop == (0.5 if scenario == "comm-reduced" else 0.0)


def test_a_scenario_file_by_path_and_a_profile_named_by_a_layer(tmp_path):
    """A scenario given as a file; a profile named in the file (not a flag) is
    the bottom layer's defaults for all three, and a flag's profile wins."""
    scenario = write(tmp_path, "mine.toml", "[comm]\ndrop = 0.3\n")
    file = write(tmp_path, "run.toml", 'profile = "reference-code"\n' + FILE)
    got = all_three(file=file, scenario=scenario, settings=SETTINGS, seed=SEED)
    assert len({repr(to_dict(c)) for c in got.values()}) == 1, got
    cfg = got["cli"]
    assert cfg.profile == "reference-code" and cfg.controller.dmvd.voter_rule == "two-neighbours"
    assert cfg.comm.drop == 0.3 and cfg.controller.leader.k == 3
    paper = all_three(file=file, scenario=scenario, profile="paper", settings=SETTINGS, seed=SEED)
    assert {c.profile for c in paper.values()} == {"paper"}
    assert {c.controller.dmvd.voter_rule for c in paper.values()} == {"random-neighbour"}


def test_a_scenario_that_names_a_profile_gives_its_defaults(tmp_path):
    """Before the one pipeline, a profile named by a scenario only relabelled
    the config (profile = "reference-code" over the paper's values)."""
    scenario = write(tmp_path, "ref.toml", 'profile = "reference-code"\n[noise]\nground = 0.1\n')
    for name, cfg in all_three(scenario=scenario, settings=SETTINGS, seed=SEED).items():
        assert cfg.profile == "reference-code", name
        assert cfg.controller.leader.n_op == 11 and cfg.controller.dmvd.quality_floor, name
        assert cfg.noise.ground == 0.1


def test_the_whole_is_checked_once_after_every_layer(tmp_path):
    """A scenario whose arena is too small for the default 100 robots is right
    for the robots the settings give: every entry point takes it (a sweep
    checked the scenario's layer alone and refused it)."""
    scenario = write(tmp_path, "small.toml", "[arena]\nsize = 2.0\n")
    got = all_three(scenario=scenario, settings={"robots": 10}, seed=SEED)
    assert {(c.robots, c.arena.size) for c in got.values()} == {(10, 2.0)}
    errors = errors_of(scenario=scenario, settings={"max_time": 30.0}, seed=SEED)
    assert len(set(errors.values())) == 1, errors
    assert f"'robots' in {scenario} and command line: 100 robots" in errors["cli"]


def test_api_plugin_keys_dotted_beside_the_strategy(monkeypatch):
    """``subcdm.config(QUORUM, **{"strategy.QUORUM.k": 2})``: the strategy and
    its own key together, as a sweep point holds them (the API used to drop
    the key: the strategy's name replaced the section it was in)."""
    monkeypatch.syspath_prepend(PLUGINS)
    api = subcdm.config(QUORUM, robots=10, **{f"strategy.{QUORUM}.k": 2})
    spec = load_spec(None, {"strategy": QUORUM, "robots": "10", f"strategy.{QUORUM}.k": "2"},
                     {"seeds": "7"})
    [task] = expand(spec)
    assert api.strategy_params == {QUORUM: {"k": 2}}
    assert to_dict(api) == to_dict(config_for(task))
    assert to_dict(subcdm.config(QUORUM, robots=10, strategy_params={"k": 2})) == to_dict(api)


# ----------------------------------------------------------------------- same errors

def test_a_bad_key_in_the_file_is_the_same_error_naming_it_and_the_file(tmp_path):
    file = write(tmp_path, "bad.toml", "robots = 30\n[arena]\nsise = 8\n")
    errors = errors_of(file=file, settings=SETTINGS, seed=SEED)
    assert len(set(errors.values())) == 1, errors
    assert errors["cli"].startswith(f"unknown key 'arena.sise' in {file}; known keys of [arena]")


def test_a_bad_value_in_the_scenario_is_the_same_error_naming_its_file(tmp_path):
    scenario = write(tmp_path, "bad-scenario.toml", "[noise]\nground = 2\n")
    errors = errors_of(scenario=scenario, settings=SETTINGS, seed=SEED)
    assert len(set(errors.values())) == 1, errors
    assert errors["cli"] == f"'noise.ground' in {scenario}: must be in [0, 1], got 2.0"


@pytest.mark.parametrize("key,value,text", [
    ("black", 1.5, "'black' in command line: must be in [0, 1], got 1.5"),
    ("robots", 0, "'robots' in command line: must be >= 1, got 0"),
    ("max_time", 0.0, "'max_time' in command line: must be greater than 0, got 0.0"),
    ("strategy", "voting", "'strategy' in command line: "),
])
def test_a_bad_setting_is_the_same_error_naming_the_key(tmp_path, key, value, text):
    errors = errors_of(file=write(tmp_path, "run.toml", FILE),
                       settings={**SETTINGS, key: value}, seed=SEED)
    assert len(set(errors.values())) == 1, errors
    assert errors["cli"].startswith(text), errors["cli"]


def test_a_clash_of_layers_is_the_same_error_naming_every_layer(tmp_path):
    """Checked once as a whole: the file's arena and the settings' robots."""
    file = write(tmp_path, "run.toml", "[arena]\nsize = 1.0\n")
    errors = errors_of(file=file, settings={"robots": 100}, seed=SEED)
    assert len(set(errors.values())) == 1, errors
    assert errors["cli"].startswith(f"'robots' in {file} and command line: 100 robots")
    assert "at most 14" in errors["cli"]


def test_the_command_lines_say_it_in_one_line_with_exit_2(tmp_path, capsys, monkeypatch):
    """`subcdm simulate` and `subcdm sweep` (dry run) on the same bad file:
    exit 2, the same line, nothing run."""
    monkeypatch.chdir(tmp_path)
    file = write(tmp_path, "bad.toml", "[arena]\nsise = 8\n")
    lines = []
    for argv in (["simulate", "--config", file, "--quiet", "--out", str(tmp_path / "r")],
                 ["sweep", file, "--dry-run", "--out", str(tmp_path / "s.jsonl")]):
        assert cli_main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert "Traceback" not in err and len(err.splitlines()) == 1, err
        lines.append(err)
    assert lines[0] == lines[1], lines
    assert lines[0].startswith(f"subcdm: config error: unknown key 'arena.sise' in {file}")
    assert sorted(os.listdir(tmp_path)) == ["bad.toml"]


def test_no_layers_is_the_defaults_and_an_empty_layer_is_not_named():
    assert layered() == Config() == layered(settings=[({}, "command line")])
    with pytest.raises(ConfigError) as err:
        layered(settings=[({}, "command line"), ({"arena": {"size": 1.0}}, "x.toml")])
    assert str(err.value).startswith("'robots' in x.toml: 100 robots"), str(err.value)
