"""The notebooks run top to bottom (nbclient, in a temp dir) and are stored without outputs.

Skips the execution tests cleanly when nbclient / nbformat / ipykernel are not installed."""
import json
import re
from pathlib import Path

import pytest

NB_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = ["01_drift_walkthrough.ipynb", "02_real_recording.ipynb"]


def _kernel_for_this_python(root: Path) -> str:
    """A kernelspec that runs *this* interpreter, found first via JUPYTER_PATH (a user-level
    'python3' kernel pointing at another Python must not be picked up)."""
    import os
    import sys
    spec = root / "kernels" / "ogfg-test"
    spec.mkdir(parents=True, exist_ok=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "ogfg test", "language": "python"}))
    os.environ["JUPYTER_PATH"] = str(root) + os.pathsep + os.environ.get("JUPYTER_PATH", "")
    return "ogfg-test"


def execute(name, cwd, timeout=120):
    """Execute a notebook with nbclient in ``cwd``; returns (notebook, all text output)."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    nb = nbformat.read(NB_DIR / name, as_version=4)
    kernel = _kernel_for_this_python(Path(cwd) / "jupyter")
    nbclient.NotebookClient(nb, timeout=timeout, kernel_name=kernel,
                            resources={"metadata": {"path": str(cwd)}}).execute()
    text = []
    for cell in nb.cells:
        for o in cell.get("outputs", []):
            if o.get("output_type") == "stream":
                text.append(o["text"])
            elif "data" in o:
                text.append(o["data"].get("text/markdown", "") or o["data"].get("text/plain", ""))
    return nb, "\n".join(text)


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_stored_without_outputs(name):
    nb = json.loads((NB_DIR / name).read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code and all(c["outputs"] == [] and c["execution_count"] is None for c in code)


def test_drift_walkthrough_runs(tmp_path):
    nb, text = execute("01_drift_walkthrough.ipynb", tmp_path)
    n_img = sum("image/png" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))
    assert n_img >= 4                                   # trajectory, slip timeline, zoom, bias
    m = re.search(r"translation error: OG ([\d.]+) %  ->  smoothed ([\d.]+) %", text)
    assert m and float(m.group(2)) < 0.2 * float(m.group(1))
    m = re.search(r"slip flags: precision ([\d.]+), recall ([\d.]+)", text)
    assert m and float(m.group(1)) > 0.7 and float(m.group(2)) > 0.7
    # section 8: a loop closure and a user GNSS factor, ogfg's solve == gtsam LM on the same graph
    m = re.search(r"max \|position difference\|: ([\d.e+-]+) m", text)
    assert m and float(m.group(1)) <= 1e-6
    assert "extra factors: 3" in text


def test_real_recording_runs(tmp_path):
    from conftest import HUSKY_BAG
    nb, text = execute("02_real_recording.ipynb", tmp_path)
    if HUSKY_BAG.is_file():
        m = re.search(r"position-only metric vs GPS: t_err ([\d.]+) %", text)
        assert m and 2.0 < float(m.group(1)) < 8.0
        assert any("image/png" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))
    else:
        assert "Recording not found" in text


def test_real_recording_skips_without_data(tmp_path, monkeypatch):
    monkeypatch.setenv("OGFG_RECORDING", str(tmp_path / "no-such.bag"))
    nb, text = execute("02_real_recording.ipynb", tmp_path)
    assert "Recording not found" in text and "position-only" not in text
    assert not any("image/png" in o.get("data", {}) for c in nb.cells for o in c.get("outputs", []))
