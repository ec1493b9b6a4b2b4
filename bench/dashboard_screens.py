"""Screens of the Prefect dashboard for one build: a loopback `prefect server start`, a build of an entry against
it, then headless Chromium captures the flow run page, its artifacts tab, the summary and a preview artifact.

Usage: `.venv/bin/python bench/dashboard_screens.py [ENTRY.yaml] [--out DIR] [--store URL]` (default: the shipped MNI152
entry; PNGs go to DIR, default `build/screens`). Needs Debian's `chromium`. Prints the URL and file of each
screen, and the artifacts the run carries, so what the screens show can be checked against the API.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.prefect_server import ENV, prefect_server  # noqa: E402


def say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def shoot(url: str, png: Path, size: str = "1600,1400", wait_ms: int = 15000) -> None:
    """One screenshot of `url` after `wait_ms` of virtual time (the UI is a single-page app that loads data)."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise SystemExit("chromium is not installed (apt-get install chromium)")
    subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                    f"--window-size={size}", f"--virtual-time-budget={wait_ms}", f"--screenshot={png}", url],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=180)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("entry", nargs="?", type=Path, default=ROOT / "catalog" / "mni152.yaml")
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "screens")
    parser.add_argument("--store", default=None, help="artifact store (default: a fresh one; a warm one is quicker)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp, prefect_server(Path(tmp) / "home", ui=True) as api:
        env = dict(ENV, PREFECT_API_URL=api, PREFECT_HOME=str(Path(tmp) / "client"))
        cmd = [str(Path(sys.executable).parent / "nestcraft"), "build", str(args.entry), "--out",
               str(Path(tmp) / "out"), "--store", args.store or str(Path(tmp) / "store.zarr")]
        subprocess.run(cmd, env=env, check=True)
        os.environ["PREFECT_API_URL"] = api
        from prefect.client.orchestration import get_client

        with get_client(sync_client=True) as client:
            run = client.read_flow_runs()[0]
            arts = client.read_artifacts()
        ui = api.removesuffix("/api") + "/v2"  # the V2 dashboard (V1 is deprecated)
        pages = {"flow-run": f"{ui}/runs/flow-run/{run.id}",
                 "flow-run-artifacts": f"{ui}/runs/flow-run/{run.id}?tab=Artifacts"}
        for art in arts:
            if art.key and (art.key.endswith("-summary") or art.key.endswith("-preview")):
                pages[art.key] = f"{ui}/artifacts/artifact/{art.id}"
        say(f"run {run.name!r}: {run.state_name}; artifacts: {', '.join(sorted(a.key or '?' for a in arts))}")
        for name, url in pages.items():
            png = args.out / f"{name}.png"
            shoot(url, png, size="1600,3400" if name.endswith("-summary") else "1600,1400")  # the whole summary
            say(f"{name}: {url} -> {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
