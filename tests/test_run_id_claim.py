"""Run ids are claimed (issue 26, High 2): a second orchestrator with the same
``--run-id`` on one router is refused before it starts anything (one line
naming the id, exit 2), and the first run goes on unmixed: its trace is the
in-process engine's. Real routers (zenohd, and the Python router of the same
deploy config), real `subcdm run` processes."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from subcdm.core import protocol as P
from subcdm.core.config import build
from subcdm.core.zenoh_session import open_session
from deploy_support import credentials, free_port, router_argv, run_flags, stop, wait_listening
from deploy_support import zenohd  # noqa: F401  (fixture)
from subcdm.orchestrator.running.inprocess import InProcessEngine

RUN_ID = "claimed-run"


def subcdm_run(tmp_path, endpoint, creds, seed, max_time, *extra):
    env = dict(os.environ, SUBCDM_USER="orchestrator", SUBCDM_CREDENTIALS=creds["router"])
    argv = [sys.executable, "-m", "subcdm.orchestrator", "run", "--robots", "10", "--seed", str(seed),
            "--max-time", str(max_time), "--run-id", RUN_ID, "--connect", endpoint, "--quiet",
            "--out", str(tmp_path / f"out{seed}"), *extra, *run_flags()]
    return subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)


def wait_for_orchestrator(endpoint, creds, timeout_s=60.0):
    """Until the run's orchestrator token is on the router (a witness: the
    read-only recorder user)."""
    with open(creds["recorder"]) as fh:
        password = fh.read().strip().partition(":")[2]
    s = open_session(mode="client", connect=[endpoint], user="recorder", password=password)
    try:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if any(r.ok is not None for r in s.liveliness().get(
                    P.alive_key(RUN_ID, "orchestrator", "*"), timeout=2.0)):
                return
            time.sleep(0.2)
        raise TimeoutError("the first orchestrator never declared its token")
    finally:
        s.close()


def _two_orchestrators(kind, tmp_path, zenohd_bin=None):
    creds = credentials(tmp_path)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen(router_argv(kind, endpoint, creds["router"], zenohd_bin),
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    first = second = None
    try:
        wait_listening("127.0.0.1", port, router)
        first = subcdm_run(tmp_path, endpoint, creds, 7, 30.0)
        wait_for_orchestrator(endpoint, creds)
        t0 = time.monotonic()
        # --trace: the refused run must leave no file at all in its --out
        second = subcdm_run(tmp_path, endpoint, creds, 8, 30.0, "--trace")
        out2, err2 = second.communicate(timeout=60)
        refused_in = time.monotonic() - t0
        out1, err1 = first.communicate(timeout=300)
    finally:
        for p in (first, second):
            if p is not None and p.poll() is None:
                stop(p)
        stop(router)
    assert second.returncode == 2, (out2, err2)
    lines = err2.strip().splitlines()
    assert len(lines) == 1 and f"run id {RUN_ID!r} is in use" in lines[0], err2
    assert not (tmp_path / "out8").exists() or not os.listdir(tmp_path / "out8"), \
        f"the refused run left {os.listdir(tmp_path / 'out8')}"
    assert first.returncode == 0, (out1, err1)
    [path] = (tmp_path / "out7").glob("*.json")
    result = json.loads(path.read_text())
    assert result["status"] == "complete"
    cfg = build({"strategy": "distributed", "robots": 10, "seed": 7, "black": 0.44,
                 "max_time": 30.0})
    assert result["trace_sha256"] == InProcessEngine(cfg).run()["trace_sha256"], "mixed"
    return refused_in, result["timings"].get("run_id_claim_s")


def test_a_second_orchestrator_on_a_live_run_id_is_refused_python_router(tmp_path):
    from conftest import measured
    refused_in, claim_s = _two_orchestrators("python", tmp_path)
    measured("second orchestrator refused after, s; the claim check's cost, s",
             (round(refused_in, 2), claim_s))


@pytest.mark.slow          # builds zenohd once (~8 min)
def test_a_second_orchestrator_on_a_live_run_id_is_refused_zenohd(tmp_path, zenohd):
    from conftest import measured
    refused_in, claim_s = _two_orchestrators("zenohd", tmp_path, zenohd)
    measured("zenohd: second orchestrator refused after, s; the claim check's cost, s",
             (round(refused_in, 2), claim_s))
