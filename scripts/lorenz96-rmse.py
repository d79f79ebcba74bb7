#!/usr/bin/env python3
"""Time-averaged RMSE of the Lorenz-96 filter against the hidden truth.

    python3 scripts/lorenz96-rmse.py --moments /tmp/l96m.parquet \
        --observations data/observations/lorenz96-40.csv [--free /tmp/l96free.parquet] \
        [--burn-in 200]

--moments is `cito moments data/scenarios/lorenz96-40-ekf.toml --out …` (the EKF);
--free, optional, is `cito moments data/scenarios/lorenz96-40.toml --out …` (the same
model with no observations: the free forecast of the mean). --observations is the
table `cito observe` wrote: `step, t, true_<x>…, <y>…`.

At every step k the RMSE is sqrt(mean over the m coordinates of (estimate − truth)²);
the figure printed is its average over the steps k = burn-in + 1 … K. Printed:

* analysis: the updated mean `mean_<x>` (after the observation of step k);
* forecast: the predicted mean `pred_mean_<x>` (one step ahead, before it);
* observations: the observations `y` themselves (≈ sqrt(R) for R = I, h(x) = x);
* free: the mean of the free run (`--free`), no observations at all.

Needs python3 and pyarrow only.
"""

import argparse
import math
import sys

import pyarrow.csv as pacsv
import pyarrow.parquet as pq


def column_dict(table):
    return {name: table.column(name).to_pylist() for name in table.column_names}


def rmse_by_step(estimate, truth, steps):
    """{step: RMSE} of the m columns `estimate` against `truth` (lists by row),
    rows matched by the step columns."""
    out = {}
    m = len(truth)
    for row, k in enumerate(steps):
        s = 0.0
        for e, t in zip(estimate, truth):
            v = e[row]
            if v is None:
                return None
            s += (v - t[row]) ** 2
        out[k] = math.sqrt(s / m)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--moments", required=True)
    ap.add_argument("--observations", required=True)
    ap.add_argument("--free")
    ap.add_argument("--burn-in", type=int, default=200)
    args = ap.parse_args()

    obs = column_dict(pacsv.read_csv(args.observations))
    truth_names = [c for c in obs if c.startswith("true_")]
    states = [c[len("true_"):] for c in truth_names]
    y_names = [c for c in obs if c not in ("step", "t") and not c.startswith("true_")]
    if len(y_names) != len(states):
        sys.exit(f"{args.observations}: {len(y_names)} observation columns for "
                 f"{len(states)} states; this script assumes h(x) = x")
    obs_row = {k: i for i, k in enumerate(obs["step"])}

    def aligned(path, prefix):
        t = column_dict(pq.read_table(path))
        missing = [prefix + s for s in states if prefix + s not in t]
        if missing:
            sys.exit(f"{path}: no columns {missing[:3]}…")
        rows = [i for i, k in enumerate(t["step"]) if k in obs_row and k > args.burn_in]
        steps = [t["step"][i] for i in rows]
        est = [[t[prefix + s][i] for i in rows] for s in states]
        tru = [[obs["true_" + s][obs_row[k]] for k in steps] for s in states]
        return est, tru, steps

    figures = []
    est, tru, steps = aligned(args.moments, "mean_")
    figures.append(("analysis (mean_)", rmse_by_step(est, tru, steps)))
    est, tru, steps = aligned(args.moments, "pred_mean_")
    figures.append(("forecast (pred_mean_)", rmse_by_step(est, tru, steps)))
    rows = [i for i, k in enumerate(obs["step"]) if k > args.burn_in]
    ysteps = [obs["step"][i] for i in rows]
    ys = [[obs[y][i] for i in rows] for y in y_names]
    tr = [[obs["true_" + s][i] for i in rows] for s in states]
    figures.append(("observations (y)", rmse_by_step(ys, tr, ysteps)))
    if args.free:
        est, tru, steps = aligned(args.free, "mean_")
        figures.append(("free run (mean_)", rmse_by_step(est, tru, steps)))

    print(f"m = {len(states)}, steps {args.burn_in + 1}..{max(obs['step'])} "
          f"(burn-in {args.burn_in})")
    for name, by_step in figures:
        if not by_step:
            print(f"{name:24s} n/a (null values)")
            continue
        v = list(by_step.values())
        mean = sum(v) / len(v)
        print(f"{name:24s} time-averaged RMSE {mean:.4f}   "
              f"(min {min(v):.4f}, max {max(v):.4f}, {len(v)} steps)")


if __name__ == "__main__":
    main()
