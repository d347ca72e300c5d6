"""``ogfg demo`` as a new user runs it: wall time, the printed table, and its report.html opened in a
headless browser (console errors, images that decode, a screenshot).

    /work/venv/bin/python experiments/demo_report.py [--quick] [--out DIR]

1. ``ogfg demo --out <tmp>/demo`` in a fresh interpreter (imports included), timed; its stdout is
   kept (the OG vs smoothed table).
2. report.html in headless chromium (``apt-get install -y chromium``; skipped with a note when
   absent), exactly::

       chromium --headless --no-sandbox --disable-gpu --no-first-run --disable-background-networking \\
         --disable-component-update --disable-sync --user-data-dir=<new tmp dir> --enable-logging=stderr \\
         --v=0 --screenshot=demo_report.png --window-size=1280,2400 file://<copy of report.html>

   The copy has a probe script appended that logs how many images decoded; every other console
   line (script errors, failed loads) counts as an error.
3. Writes ``demo.md`` (command, wall time, table, browser check), ``demo_report.png`` (the
   screenshot) and ``demo_trajectory.png`` (the demo's trajectory figure, shown in the README)
   into ``experiments/results/`` (or ``--out``). ``--quick``: the same (the demo is the quick part)
   without the screenshot.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--enable-logging=stderr", "--v=0"]
PROBE = ("<script>window.addEventListener('load', () => { const im = [...document.images]; "
         "console.log('ogfg-images ' + im.length + ' ' + im.filter(i => i.complete && i.naturalWidth > 0).length); });"
         "</script>\n")


def chromium():
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def browser_check(report: Path, tmp: Path, screenshot: Path | None) -> dict:
    """Console lines of the report in headless chromium, the images that decoded, the screenshot."""
    probe = tmp / "report_probe.html"
    probe.write_text(report.read_text() + PROBE)
    res = {}
    for mode in (["--dump-dom"], [f"--screenshot={screenshot}", "--window-size=1280,2400"] if screenshot else None):
        if mode is None:
            continue
        prof = Path(tempfile.mkdtemp(dir=tmp, prefix="chromium-profile-"))
        p = subprocess.run([chromium(), *FLAGS, f"--user-data-dir={prof}", *mode, probe.as_uri()],
                           capture_output=True, text=True, timeout=120)
        console = [ln.split("] ", 1)[-1] for ln in p.stderr.splitlines() if ":CONSOLE" in ln]
        res.setdefault("console", console)
    images = [ln for ln in res["console"] if ln.startswith('"ogfg-images')]
    res["errors"] = [ln for ln in res["console"] if not ln.startswith('"ogfg-images')]
    n, ok = (int(x) for x in images[0].split('"')[1].split()[1:3]) if images else (0, 0)
    res.update(images=n, decoded=ok)
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="no screenshot")
    ap.add_argument("--out", type=Path, default=ROOT / "experiments" / "results")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="demo_report_") as tmp:
        tmp = Path(tmp)
        demo = tmp / "demo"
        cmd = [sys.executable, "-m", "ogfg.cli", "demo", "--out", str(demo)]
        t0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp, timeout=600)
        wall = time.perf_counter() - t0
        load = os.getloadavg()[0]
        if p.returncode != 0:
            raise SystemExit(f"ogfg demo failed:\n{p.stdout}\n{p.stderr}")
        shutil.copy(demo / "trajectory.png", args.out / "demo_trajectory.png")
        lines = p.stdout.splitlines()
        table = "\n".join(lines[1:next(i for i, ln in enumerate(lines) if ln.startswith("results in"))])
        shot = None if args.quick else args.out / "demo_report.png"
        if chromium():
            b = browser_check(demo / "report.html", tmp, shot)
            check = (f"{len(b['errors'])} console error(s){': ' + '; '.join(b['errors']) if b['errors'] else ''}; "
                     f"{b['decoded']} of {b['images']} figures decoded")
        else:
            b, check = None, "skipped: no chromium (apt-get install -y chromium)"
    print(p.stdout)
    print(f"wall time {wall:.1f} s; browser check: {check}")
    md = f"""# `ogfg demo` (`python experiments/demo_report.py{' --quick' if args.quick else ''}`)

`ogfg demo --out DIR` in a fresh interpreter: **{wall:.1f} s** wall time (imports included) on this machine
({os.cpu_count()} cores, shared: load average {load:.1f} while measuring).

```
{table}
```

report.html in headless chromium: {check}.{'' if args.quick or b is None else ' Screenshot: [demo_report.png](demo_report.png).'}
The trajectory figure: [demo_trajectory.png](demo_trajectory.png).
"""
    (args.out / "demo.md").write_text(md)
    if b is not None and (b["errors"] or b["decoded"] != b["images"]):
        raise SystemExit(f"report.html: {check}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
