"""sweeps/capped.py finds the runs of a store that reached their time cap and
have no longer-cap rerun yet (sweeps/long-cap.sh reruns what it prints)."""
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SWEEP = os.path.join(ROOT, "docs", "sweep")


def capped(*args):
    out = subprocess.run([sys.executable, os.path.join(ROOT, "sweeps", "capped.py"), *args],
                         capture_output=True, text=True, timeout=120)
    return out.returncode, out.stdout.splitlines(), out.stderr


def test_it_finds_the_disturbance_runs_the_long_cap_list_named_by_hand():
    """The 11 cells (33 runs) long-cap.sh listed by hand before it used this
    script, found again from the committed disturbance store's rows."""
    rc, lines, _ = capped(os.path.join(SWEEP, "robustness.jsonl.gz"))
    assert rc == 0
    by_cell = {" ".join(ln.split()[:6]): ln.split()[-1].split(",") for ln in lines}
    assert by_cell["--strategy leader --black 0.44 --scenario noise-40"] == sorted(
        "381472332,1262315925,38817230,1665169945,2056214050,488569669,1581048873,434398278"
        .split(","), key=int)
    assert by_cell["--strategy distributed --black 0.4 --scenario noise-40"] == ["488569669"]
    assert sum(len(v) for v in by_cell.values()) >= 33
    # no whole-swarm run reaches the cap at the hand list's floors, 0.40 and 0.44; at
    # the hard floor 0.46 (issue 30's two more floors) two do, under 30 and 40 % noise
    swarm = sorted(c for c in by_cell if c.split()[1] == "swarm")
    assert swarm == ["--strategy swarm --black 0.46 --scenario noise-30",
                     "--strategy swarm --black 0.46 --scenario noise-40"], swarm


def test_runs_already_rerun_are_left_out(tmp_path):
    """With the committed long-cap store every capped run of the committed
    disturbance store has its rerun (sweeps/long-cap.sh was run to the end),
    so nothing is left; controls: the same store without its reruns names
    runs (above), a store of decided runs names none, a missing one exits 2."""
    rc, lines, _ = capped(os.path.join(SWEEP, "robustness.jsonl.gz"),
                          "--reruns", os.path.join(SWEEP, "long-cap.jsonl.gz"))
    assert (rc, lines) == (0, [])
    import gzip
    import json
    with gzip.open(os.path.join(SWEEP, "robustness.jsonl.gz"), "rt") as fh:
        decided = [ln for ln in (next(fh) for _ in range(50))
                   if json.loads(ln).get("decision") is not None][:5]
    assert decided
    (tmp_path / "decided.jsonl").write_text("".join(decided))
    rc, lines, _ = capped(str(tmp_path / "decided.jsonl"))
    assert (rc, lines) == (0, [])
    rc, lines, err = capped(str(tmp_path / "missing.jsonl"))
    assert rc == 2 and "no such store" in err
