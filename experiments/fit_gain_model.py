"""Which cheap score picks the candidate with the largest actual rendering gain?

Reads the ``candidates.jsonl`` files of ``experiments/gain_oracle.py`` (every screened
candidate of every planned step: its features and the PSNR gain its image actually brought
to the oracle views) and compares, step by step, the candidate each rule would take with
the best one: the mean gain of the rule's choice, its regret against the best, and how
often it is the best. The rules are each feature alone (``max-view-distance``'s angle,
``probe-coverage``'s and ``uncertainty-probes``' scores, the candidate's utility) and a
linear score of the standardised features fitted to the gains within each step (ridge,
leave-one-object-out), whose weights, fitted on every object, are printed last. Before
them, per phase of the mission (``--phases``), the Spearman correlation within a step
between each feature and the gain, averaged over the steps.

    python experiments/fit_gain_model.py runs/gain_oracle/candidates.jsonl
"""
from __future__ import annotations

import argparse
import json

import numpy as np
from scipy import stats

FEATURES = ("mvd_rad", "probe_cov_rad", "probe_unc_rad", "utility", "elevation")
"""The features every ``candidates.jsonl`` holds; newer ones add ``probe_easy_rad`` (the probes
weighted by ``1 / u``) and ``probe_red_rad`` (by their reducibility), for ``--features``."""


def load(paths):
    steps = []
    for path in paths:
        with open(path) as f:
            steps += [json.loads(line) for line in f if line.strip()]
    return steps


def step_matrix(step, features=FEATURES):
    """Features ``(K, F)``, standardised within the step (so that the score ranks), and gains ``(K,)``."""
    x = np.array([[c[k] for k in features] for c in step["candidates"]], float)
    x = (x - x.mean(0)) / np.where(x.std(0) > 1e-12, x.std(0), 1.0)
    y = np.array([c["gain_db"] for c in step["candidates"]], float)
    return x, y


def fit(steps, alpha=1.0, features=FEATURES):
    xs, ys = zip(*(step_matrix(s, features) for s in steps))
    x, y = np.concatenate(xs), np.concatenate([v - v.mean() for v in ys])
    return np.linalg.solve(x.T @ x + alpha * np.eye(x.shape[1]), x.T @ y)


def evaluate(steps, choose, features=FEATURES):
    gains, regrets, hits = [], [], []
    for s in steps:
        x, y = step_matrix(s, features)
        i = choose(s, x)
        gains.append(y[i])
        regrets.append(y.max() - y[i])
        hits.append(y[i] == y.max())
    return np.mean(gains), np.mean(regrets), np.mean(hits)


def phase_correlations(steps, phases, features=FEATURES) -> dict:
    """``{(lo, hi): {feature: mean within-step Spearman with the gain}}`` over the steps with
    ``lo <= n_views <= hi``."""
    out = {}
    for lo, hi in phases:
        rho = {f: [] for f in features}
        for s in steps:
            if lo <= s["n_views"] <= hi:
                gain = [c["gain_db"] for c in s["candidates"]]
                for f in features:
                    values = [c[f] for c in s["candidates"]]
                    if np.ptp(values) > 0 and np.ptp(gain) > 0:
                        rho[f].append(stats.spearmanr(values, gain)[0])
        out[(lo, hi)] = {f: float(np.mean(v)) if v else float("nan") for f, v in rho.items()}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+")
    ap.add_argument("--alpha", type=float, default=1.0)
    ap.add_argument("--features", nargs="+", default=list(FEATURES),
                    help="the candidates' features to compare and fit (default: those every file holds)")
    ap.add_argument("--from-views", type=int, default=2, help="only steps with at least this many views taken")
    ap.add_argument("--phases", type=int, nargs="+", default=[2, 6, 12, 20],
                    help="bounds of the phases (views taken) of the correlation table: 2 6 12 20 is 2-5, 6-11, 12-19")
    a = ap.parse_args()
    features = tuple(a.features)
    steps = [s for s in load(a.files) if s["n_views"] >= a.from_views and len(s["candidates"]) > 1]
    missing = sorted({f for s in steps for c in s["candidates"] for f in features if f not in c})
    if missing:
        raise SystemExit(f"error: the candidates have no feature {', '.join(missing)}; "
                         f"those of the first: {', '.join(k for k in steps[0]['candidates'][0] if k != 'gain_db')}")
    objects = sorted({s["object"] for s in steps})
    print(f"{len(steps)} steps of {len(objects)} objects, {sum(len(s['candidates']) for s in steps)} candidates")
    phases = [(lo, hi - 1) for lo, hi in zip(a.phases[:-1], a.phases[1:])]
    print("| views taken | " + " | ".join(features) + " |")
    print("| --- |" + " ---: |" * len(features))
    for (lo, hi), rho in phase_correlations(steps, phases, features).items():
        print(f"| {lo}-{hi} | " + " | ".join(f"{rho[f]:+.2f}" for f in features) + " |")
    rules = {"best (oracle)": lambda s, x: int(np.argmax([c["gain_db"] for c in s["candidates"]]))}
    for k in features:
        rules[k] = (lambda k: lambda s, x: int(np.argmax([c[k] for c in s["candidates"]])))(k)
    rows = {name: evaluate(steps, rule, features) for name, rule in rules.items()}
    # the fitted score, leave one object out
    chosen_gain, regret, hit = [], [], []
    for obj in objects:
        w = fit([s for s in steps if s["object"] != obj], a.alpha, features)
        g, r, h = evaluate([s for s in steps if s["object"] == obj], lambda s, x: int(np.argmax(x @ w)), features)
        n = sum(s["object"] == obj for s in steps)
        chosen_gain += [g] * n
        regret += [r] * n
        hit += [h] * n
    rows["fitted (leave one object out)"] = (np.mean(chosen_gain), np.mean(regret), np.mean(hit))
    print("| rule | mean gain of its choice [dB] | regret [dB] | best in |")
    print("| --- | ---: | ---: | ---: |")
    for name, (g, r, h) in rows.items():
        print(f"| {name} | {g:+.3f} | {r:.3f} | {100 * h:.0f} % |")
    w = fit(steps, a.alpha, features)
    print(json.dumps({"features": list(features), "weights": [round(float(v), 5) for v in w],
                      **{f"gain_{k.split(' ')[0]}": round(float(v[0]), 4) for k, v in rows.items()}}))


if __name__ == "__main__":
    main()
