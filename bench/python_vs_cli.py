"""Times the Python module against the command line on the same work
(issue 16, item 4): read the demo's 1500-frame trial and calibrate it with
method="geometric" and no bootstrap, writing the model.

    python bench/python_vs_cli.py [--repeats 9] [--cli target/release/handkin] [--trial demo/trial.trc]

Both run the same release build of the library. The CLI is timed as a
whole process (`handkin calibrate TRIAL --method geometric --bootstrap 0
--out M`); the module in one process (`handkin.read` + `handkin.calibrate`
+ `Model.save`), as a notebook runs it, and also as a fresh `python -c`
process (which adds the interpreter's start and the imports of numpy and
handkin). Each figure is the median of the repeats, after one warm-up run
of each. Prints one line per way and the ratios; --json prints one object.
"""

import argparse
import json
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time
import warnings

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--cli", default=str(ROOT / "target" / "release" / "handkin"))
    ap.add_argument("--trial", default=None, help="default: demo/trial.trc, else simulated like it")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    import handkin

    tmp = pathlib.Path(tempfile.mkdtemp(prefix="handkin-bench-"))
    trial = pathlib.Path(a.trial) if a.trial else ROOT / "demo" / "trial.trc"
    if not trial.exists():
        # The demo's trial: coupled motion, the default seed.
        subprocess.run(
            [a.cli, "simulate", "--out", str(tmp / "demo"), "--motion", "coupled",
             "--seed", str(handkin.DEFAULT_SEED)],
            check=True, capture_output=True,
        )
        trial = tmp / "demo" / "trial.trc"
    cli_out, py_out = tmp / "cli.json", tmp / "py.json"

    def cli_once():
        t0 = time.perf_counter()
        subprocess.run(
            [a.cli, "calibrate", str(trial), "--method", "geometric", "--bootstrap", "0",
             "--out", str(cli_out)],
            check=True, capture_output=True,
        )
        return time.perf_counter() - t0

    def py_once():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", handkin.HandkinWarning)
            t0 = time.perf_counter()
            t = handkin.read(trial)
            m = handkin.calibrate(t, method="geometric", bootstrap=0)
            m.save(py_out)
            return time.perf_counter() - t0

    code = (
        "import warnings, handkin; warnings.simplefilter('ignore');"
        f"handkin.calibrate(handkin.read({str(trial)!r}), method='geometric', bootstrap=0)"
        f".save({str(py_out)!r})"
    )

    def py_process_once():
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
        return time.perf_counter() - t0

    ways = {"cli": cli_once, "python": py_once, "python_process": py_process_once}
    for f in ways.values():
        f()  # warm-up: the file in the page cache, the module loaded
    times = {k: [] for k in ways}
    for _ in range(a.repeats):
        for k, f in ways.items():
            times[k].append(f())
    med = {k: statistics.median(v) for k, v in times.items()}
    same = cli_out.read_bytes() == py_out.read_bytes()
    result = {
        "trial": str(trial),
        "repeats": a.repeats,
        "median_s": med,
        "ratio_python_to_cli": med["python"] / med["cli"],
        "ratio_python_process_to_cli": med["python_process"] / med["cli"],
        "same_model_bytes": same,
    }
    if a.json:
        print(json.dumps(result))
    else:
        print(f"read + calibrate(method='geometric', bootstrap=0) of {trial}, median of {a.repeats}:")
        print(f"  CLI process             {med['cli'] * 1e3:8.1f} ms")
        print(f"  Python, in process      {med['python'] * 1e3:8.1f} ms  ({result['ratio_python_to_cli']:.2f}x the CLI)")
        print(f"  Python, fresh process   {med['python_process'] * 1e3:8.1f} ms  ({result['ratio_python_process_to_cli']:.2f}x the CLI)")
        print(f"  the same model file: {'yes' if same else 'NO'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
