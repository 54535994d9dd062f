"""Are the numbers unchanged? The reference configurations run at another revision and at this
checkout, side by side, and every numeric leaf of their metrics.json compared (relative).

    .venv/bin/python benchmarks/reference_metrics.py --against REV [--tolerance 1e-9] [--only NAME,...]

The configurations (``CONFIGS``) cover each path a refactor of the job can move: on A-KIT the
real-DVL setup (clock offsets fitted against GT, the calibrated installation, GT's velocity on its
track) with LS and with MOGPRSensor on GT labels, and the paper's setup; on the simulator the
clock-offset state with every DVL state, depth, fixes, the beam update and the smoother, missing
beams, and MOGPRSensor with the offset state. REV and this checkout (its HEAD with its uncommitted
changes and new files) are checked out into temporary worktrees at paths of one length; both
trees run with this checkout's virtual environment, one thread, no tracking, fresh caches, and
address-space randomisation off (``setarch -R`` where it works): numpy's and BLAS's kernels take
paths that depend on an array's alignment, so with it on, a run's last bits change from one process
to the next, and MOGPRSensor's L-BFGS fit amplifies them (docs/benchmarks.md). What says how long a
step took (``timings``, ``train_seconds``, ``training.seconds``) is not compared.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Iterator

ROOT = Path(__file__).resolve().parents[1]
AKIT = ROOT.parent / "shared" / "data" / "A-KIT"
SIM = ["data=sim", "data.sim.n_trajectories=3", "data.sim.duration_s=120", "data.sim.gt_samples=120",
       "data.train=[1,2]", "data.test=[3]"]
CONFIGS = {
    "real_ls": ["+experiment=real_dvl", "estimator=ls_honest", f"data.root={AKIT}"],
    "paper_ls": ["+experiment=paper", "dvl.bias=0.011", "estimator=ls", f"data.root={AKIT}"],
    "real_gp": ["+experiment=real_dvl", "estimator=mogpr_sensor_gt", f"data.root={AKIT}"],
    "sim_full": [*SIM, "+dvl_error=time_offset", "ekf.dvl_states=[scale_factor,misalignment,beam_bias,time_offset]",
                 "ekf.update=beams", "ekf.aiding=[depth,position_fix]", "ekf.smoother=rts", "estimator=ls_honest"],
    "sim_drop": [*SIM, "+dropout=p25", "ekf.smoother=rts", "estimator=ls_honest", "ekf.aiding=[depth]"],
    "sim_gp": [*SIM, "estimator=mogpr_sensor", "ekf.dvl_states=[time_offset]", "+dvl_error=time_offset"],
}
#: Leaves that time a step, not compute a number.
TIMED = ("timings", "train_seconds", "seconds", "description")


def leaves(tree: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """Every leaf of a JSON tree with its path, less the ``TIMED`` keys."""
    if isinstance(tree, dict):
        for k, v in tree.items():
            if k not in TIMED:
                yield from leaves(v, f"{prefix}/{k}")
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from leaves(v, f"{prefix}[{i}]")
    else:
        yield prefix, tree


def differences(a: dict, b: dict, tolerance: float) -> tuple[int, float, list[str]]:
    """The leaves compared, the worst relative difference and those beyond ``tolerance`` (and
    those in one tree only, or of a different value where not numbers)."""
    la, lb = dict(leaves(a)), dict(leaves(b))
    worst, bad = 0.0, [f"{k}: only in one" for k in sorted(set(la) ^ set(lb))]
    for k in sorted(set(la) & set(lb)):
        x, y = la[k], lb[k]
        if isinstance(x, (int, float)) and isinstance(y, (int, float)) and not isinstance(x, bool):
            if math.isnan(x) and math.isnan(y):
                continue
            r = 0.0 if x == y else abs(x - y) / max(abs(x), abs(y))
            worst = max(worst, r)
            if r > tolerance:
                bad.append(f"{k}: {x!r} vs {y!r} ({r:.1e})")
        elif x != y:
            bad.append(f"{k}: {x!r} vs {y!r}")
    return len(la), worst, bad


def fixed_addresses() -> list[str]:
    """The command prefix that runs a process with address-space randomisation off, or none where
    ``setarch -R`` is missing or not allowed (then said so)."""
    prefix = ["setarch", platform.machine(), "-R"]
    if shutil.which("setarch") and subprocess.run([*prefix, "true"], capture_output=True).returncode == 0:
        return prefix
    print("setarch -R is not available: address-space randomisation stays on, and the GP fits' last bits "
          "may change from one process to the next", file=sys.stderr)
    return []


def run(tree: Path, name: str, out: Path, prefix: list[str]) -> dict:
    """Configuration ``name`` at the code of ``tree``, its command after ``prefix``: its metrics.json."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "CI": "1"}
    args = [*prefix, sys.executable, "-m", "dvlprob", *CONFIGS[name], "hydra.mode=RUN", "tracking=off", "figures=false",
            f"cache_dir={out / 'cache'}", f"hydra.run.dir={out / name}"]
    if "data=sim" in CONFIGS[name]:
        args.append(f"data.root={out / 'sim'}")
    done = subprocess.run(args, cwd=tree, env=env, capture_output=True, text=True)
    if done.returncode:
        sys.exit(f"{name} at {tree}: exit {done.returncode}\n{done.stderr[-3000:]}")
    return json.loads((out / name / "metrics.json").read_text())


def worktree(path: Path, rev: str) -> None:
    """A detached worktree of ``rev`` at ``path``."""
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(path), rev], check=True,
                   capture_output=True)


def checkout_copy(tree: Path) -> None:
    """This checkout's uncommitted changes and new files brought into the worktree ``tree`` of its
    HEAD: both revisions then run from trees at paths of one length, which the last bits of a GP
    fit depend on (docs/benchmarks.md)."""
    diff = subprocess.run(["git", "-C", str(ROOT), "diff", "HEAD", "--binary"], check=True, capture_output=True).stdout
    if diff:
        subprocess.run(["git", "-C", str(tree), "apply", "--whitespace=nowarn"], input=diff, check=True)
    new = subprocess.run(["git", "-C", str(ROOT), "ls-files", "--others", "--exclude-standard", "-z"], check=True,
                         capture_output=True, text=True).stdout.split("\0")
    for name in filter(None, new):
        (tree / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, tree / name)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", required=True, help="the revision to compare with (a commit, a branch)")
    parser.add_argument("--tolerance", type=float, default=1e-9)
    parser.add_argument("--only", default=",".join(CONFIGS))
    args = parser.parse_args()
    names = args.only.split(",")
    if any("A-KIT" in " ".join(CONFIGS[n]) for n in names) and not AKIT.is_dir():
        sys.exit(f"A-KIT is not at {AKIT}: --only {','.join(n for n in CONFIGS if n.startswith('sim'))}")
    failed, prefix = False, fixed_addresses()
    with tempfile.TemporaryDirectory() as tmp:
        before, after = Path(tmp) / "a" / "tree", Path(tmp) / "b" / "tree"
        try:
            worktree(before, args.against)
            worktree(after, "HEAD")
            checkout_copy(after)
            for name in names:
                a = run(before, name, Path(tmp) / "before", prefix)
                b = run(after, name, Path(tmp) / "after", prefix)
                n, worst, bad = differences(a, b, args.tolerance)
                failed |= bool(bad)
                print(f"{name:>9}: {n} leaves, worst relative difference {worst:.1e}, {len(bad)} beyond "
                      f"{args.tolerance:g}", flush=True)
                for line in bad[:10]:
                    print(f"           {line}")
        finally:
            for tree in (before, after):
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
