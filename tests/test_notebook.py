"""examples/notebook.ipynb runs (issue 28, "A notebook that runs"): executed
cell by cell in a real IPython kernel with nbclient, in a fresh folder; every
cell must run without error, and what it shows must be there: the run's
summary, the matplotlib figure, the sweep's DataFrame of six runs, the summary
table, and Rerun's notebook widget with the recording."""
from __future__ import annotations

import os
import time

import pytest

from conftest import measured

NOTEBOOK = os.path.join(os.path.dirname(__file__), "..", "examples", "notebook.ipynb")


def outputs(cell, kind):
    return [o for o in cell.get("outputs", []) if kind in o.get("data", {})]


def text_of(cell) -> str:
    parts = []
    for o in cell.get("outputs", []):
        parts.append(o.get("text", ""))
        parts.append(o.get("data", {}).get("text/plain", ""))
    return "".join(parts)


COUNT_SENT = """\
import rerun_notebook
_sent = []
_send_rrd = rerun_notebook.Viewer.send_rrd
def _counting(self, data, *a, **kw):
    _sent.append(len(data))
    return _send_rrd(self, data, *a, **kw)
rerun_notebook.Viewer.send_rrd = _counting"""
SENT = "print(sum(_sent))"


@pytest.mark.slow
def test_the_notebook_runs(tmp_path):
    import nbformat                  # the test extra installs them (subcdm[notebook] too)
    from nbclient import NotebookClient
    nb = nbformat.read(NOTEBOOK, as_version=4)
    # the test's own two cells around the last one: count the bytes of the
    # recording that reach Rerun's widget (the widget's send, wrapped)
    nb.cells.insert(len(nb.cells) - 1, nbformat.v4.new_code_cell(COUNT_SENT))
    nb.cells.append(nbformat.v4.new_code_cell(SENT))
    t0 = time.monotonic()
    NotebookClient(nb, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    took = time.monotonic() - t0
    code = [c for c in nb.cells if c.cell_type == "code"]
    for c in code:
        assert not [o for o in c.outputs if o.output_type == "error"], c.source
    _, run, plot, sweep, table, recorded, _, viewer, sent = code
    assert "status complete" in text_of(run)
    assert outputs(plot, "image/png"), "no figure"
    frame = outputs(sweep, "text/html")[0]["data"]["text/html"]
    for name in ("leader", "distributed", "swarm"):
        assert name in frame
    assert frame.count("<tr") == 1 + 6           # the header and six runs
    assert "decided" in outputs(table, "text/html")[0]["data"]["text/html"]
    assert ".rrd" in text_of(recorded)
    assert outputs(viewer, "application/vnd.jupyter.widget-view+json"), "no widget shown"
    state = nb.metadata["widgets"]["application/vnd.jupyter.widget-state+json"]["state"]
    assert [m for m in state.values()
            if m["state"].get("_anywidget_id") == "rerun_notebook.Viewer"], "no Rerun viewer"
    rrd_bytes = (tmp_path / "results" / "notebook" / "recorded.rrd").stat().st_size
    assert int(text_of(sent)) >= rrd_bytes      # the whole recording went to the viewer
    # the files it wrote are where it said, in the folder it ran in
    out = tmp_path / "results" / "notebook"
    assert (out / "recorded.rrd").stat().st_size > 100_000
    assert (out / "sweep.jsonl").exists()
    measured("examples/notebook.ipynb executed (nbclient, kernel start included)", f"{took:.1f} s")
