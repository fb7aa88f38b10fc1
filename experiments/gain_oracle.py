"""How much better than farthest-point sampling could a planner be that knew the rendering
gain each candidate brings?

For each object, a mission of ``arm-nbv eval planners`` (budget, test views, resolution and
evaluation as given) in which, at every planned step, the reachable candidates are first
screened (the best ``--screen`` by ``probe-coverage``'s score, by ``max-view-distance``'s
and, with ``--screen-elevation``, by elevation), then each screened candidate is captured
in the simulator (no noise) and scored by its *actual* gain: the rise in mean PSNR of
``--oracle-views`` reachable views (a seed stream of their own, never the test views)
rendered by the network from their 5 nearest images, with the candidate's image among
them. The one with
the largest gain is taken. Choosing by ground truth makes this a ceiling, not a planner:
what a perfect predictor of the rendering gain would give among the screened candidates.
With ``--on-test-views`` the gain is scored on the evaluation's test views themselves: the
ceiling of any greedy choice among the screened candidates on the very metric reported.
With ``--references-without-arm`` the arm's pixels of the references are left out of the
oracle's renders and of the evaluation alike (``eval planners --references-without-arm``).
With ``--follow probe-coverage`` the screened candidates are scored alike but the mission
takes ``probe-coverage``'s choice (the preset's candidates, the arm bound included): the
gains are then measured on the states that planner reaches itself, the data a gain
predictor for it is fitted to (its missions are ``probe-coverage``'s, a check).

The missions are evaluated as ``arm-nbv eval planners`` evaluates them (the same test
views, points and metrics), and their result files go to ``OUT/results/`` in the same
form, so that results of other planners on the same objects, seed and settings pair with
them. Every screened candidate's features and realised gain go to
``OUT/candidates.jsonl`` (one line per step): the data a learned gain predictor is fitted
to.

    python experiments/gain_oracle.py --objects random:950 random:951 --out runs/gain_oracle \
        --pair-with outputs/val   # eval planners outputs on the same settings (--pair-reference: max-view-distance)
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch

from arm_nbv import mission as mission_module
from arm_nbv.evaluation.metrics import psnr_ssim_batch
from arm_nbv.evaluation.paired import paired_difference
from arm_nbv.evaluation.planner_comparison import (TEST_VIEW_STREAM, PlannerMission, capture_test_views, finite_mean,
                                                   mission_specs)
from arm_nbv.nn import Renderer, load_model
from arm_nbv.nn.render import nearest_references
from arm_nbv.planners import (MaxViewDistancePlanner, ProbeCoveragePlanner, Ranking, load_planner_config,
                              probe_directions, probe_gains, probe_reducibility, probe_weights)
from arm_nbv.sim import World
from arm_nbv.views import _poses, view_direction

ORACLE_STREAM = 7_100_004
"""Second word of the seed sequence of the oracle views (apart from the test views')."""
PRESET = Path(__file__).with_name("planner_variants") / "gain_oracle.yaml"
FOLLOWED = {"probe-coverage": Path(__file__).with_name("planner_variants") / "gain_oracle_follow_pc.yaml"}
"""The planners ``--follow`` takes the choice of: the preset (a copy of the planner's, under the name the
oracle replaces)."""


class GainOracle:
    """Ranks the screened candidates by the PSNR gain their captured image brings."""

    name = "gain-oracle"
    needs: frozenset[str] = frozenset()

    def __init__(self, mission, oracle_views: int, screen: int, resolution: tuple[int, int], log: list,
                 on_test_views: bool = False, by_elevation: bool = False, without_arm: bool = False,
                 follow: bool = False):
        self.m = mission
        self.follow = ProbeCoveragePlanner(mission.hemisphere, mission.planner_config) if follow else None
        self.without_arm = without_arm
        if without_arm:  # the arm left out of the images taken and of each candidate's
            mission.collection.use_hidden = True
        self.screen = screen
        self.by_elevation = by_elevation
        self.resolution = resolution
        self.log = log
        h = mission.hemisphere
        self.center = np.asarray(h.center, float)
        self.radius = float(h.radius)
        self.renderer = Renderer(load_model(mission.config.model), device="cpu")
        self.distance = MaxViewDistancePlanner(h)
        self.band = probe_directions(h, 48)
        self.band_poses = _poses(h, self.band)
        self._reducibility = load_planner_config("uncertainty-probes", rays_per_view=64, resolution=(60, 60),
                                                 fusion={"probe_weights": "reducibility"})
        self.world = World(mission.robot, mission.scene, camera=mission.camera, noise_std=0.0,
                           seed=int(mission.config.seed))
        # the test views themselves (the ceiling on the metric), or views of a stream of their own
        views = capture_test_views(mission.robot, mission.scene, mission.camera, int(mission.config.seed),
                                   oracle_views, resolution, stream=TEST_VIEW_STREAM if on_test_views else ORACLE_STREAM)
        self.gt, self.poses, self.valid = views.rgb, views.camera_to_world, ~views.arm_mask

    def _capture(self, q):
        self.world.set_configuration(q)
        return self.world.capture()

    def _psnr(self, encoded, rows, indices):
        res = self.renderer.render(encoded, self.poses[rows], self.resolution,
                                   reference_indices=[list(r) for r in indices], seed=0)
        return psnr_ssim_batch(res.rgb, self.gt[rows], self.valid[rows])[0]

    def close(self):
        self.world.close()

    def select(self, candidates, collection, rng) -> Ranking:
        poses = np.stack([np.asarray(c.camera_to_world, float) for c in candidates])
        taken = collection.pose_array
        h = self.m.hemisphere
        cdirs, tdirs = view_direction(poses, h), view_direction(taken, h)
        gain_mvd, sums = self.distance.view_distances(poses, taken)
        pc = probe_gains(cdirs, tdirs, self.band, np.ones(len(self.band)))
        by = [pc, gain_mvd] + ([cdirs[:, 2]] if self.by_elevation else [])
        screened = list(dict.fromkeys(int(i) for score in by for i in np.argsort(-score, kind="stable")[: self.screen]))
        with torch.inference_mode():
            encoded = collection.encoded(self.renderer, self.center, self.radius)
            everything = np.arange(len(self.poses))
            base_idx = nearest_references(taken, self.poses, self.center, 5)
            base = self._psnr(encoded, everything, base_idx)
            u_probe = np.asarray(self.renderer.utility(encoded, self.band_poses, max_references=5, rays_per_view=64,
                                                       resolution=(60, 60)), float)
            up = probe_gains(cdirs, tdirs, self.band, np.clip(u_probe, 0, None))
            easy = probe_gains(cdirs, tdirs, self.band, probe_weights(u_probe, -1.0))
            reducible = probe_gains(cdirs, tdirs, self.band,  # u_probe: the same render as the reducibility's own
                                    probe_reducibility(self.renderer, encoded, self.band_poses, self._reducibility,
                                                       u_probe))
            u_cand = np.asarray(self.renderer.utility(encoded, poses[screened], max_references=5, rays_per_view=64,
                                                      resolution=(60, 60)), float)
            gains = []
            for i in screened:
                cap = self._capture(candidates[i].q)
                more = encoded.extended(self.renderer.encode(cap.rgb[None], cap.camera_to_world[None],
                                                             collection.intrinsics, self.center, self.radius,
                                                             cap.arm_mask[None] if self.without_arm else None))
                idx = nearest_references(np.concatenate([taken, cap.camera_to_world[None]]), self.poses, self.center, 5)
                changed = np.array([set(a) != set(b) for a, b in zip(idx, base_idx)])
                delta = np.zeros(len(self.poses))
                if changed.any():
                    delta[changed] = self._psnr(more, everything[changed], idx[changed]) - base[changed]
                gains.append(float(np.nanmean(delta)))
        gains = np.array(gains)
        if self.follow is not None:
            order = list(self.follow.select(candidates, collection, rng).order)
        else:
            order = [screened[j] for j in np.argsort(-gains, kind="stable")]
            order += [int(i) for i in np.argsort(-pc, kind="stable") if int(i) not in order]
        scores = np.full(len(candidates), -10.0)
        scores[screened] = gains
        self.log.append({
            "object": self.m.config.object, "seed": int(self.m.config.seed), "n_views": len(collection),
            "base_psnr": float(np.nanmean(base)), "candidates": [
                {"gain_db": float(g), "mvd_rad": float(gain_mvd[i]), "mvd_sum_rad": float(sums[i]),
                 "probe_cov_rad": float(pc[i]), "probe_unc_rad": float(up[i]), "probe_easy_rad": float(easy[i]),
                 "probe_red_rad": float(reducible[i]), "utility": float(u),
                 "elevation": float(math.degrees(math.asin(np.clip(cdirs[i, 2], -1, 1)))),
                 "rank_mvd": int(np.sum(gain_mvd > gain_mvd[i])), "rank_pc": int(np.sum(pc > pc[i]))}
                for i, g, u in zip(screened, gains, u_cand)],
            "chosen": order[0], "mvd_choice_in_screen": int(np.argmax(gain_mvd)) in screened,
        })
        return Ranking(tuple(order), scores, "oracle_gain_db")


def mission_psnr(results_dir: Path, planner_word: str) -> dict:
    """``{(object, seed, test views' digest): (n_views, mean PSNR at each)}`` of the result
    files in ``results_dir`` whose planner (its file stem) is ``planner_word``; the mean is
    over the test views that have a PSNR (:func:`finite_mean`), as ``eval planners`` takes it."""
    out = {}
    for path in sorted(Path(results_dir).glob("*.json")):
        record = json.loads(path.read_text())
        spec = record["spec"]
        if record.get("status") != "ok" or Path(spec["planner"]).stem != planner_word:
            continue
        r = record["result"]
        out[(spec["object"], spec["seed"], r["test_views_sha"])] = (r["n_views"], [finite_mean(v) for v in r["psnr"]])
    return out


def _dirs(folders: str | Path | list) -> list[Path]:
    return [Path(folders)] if isinstance(folders, (str, Path)) else [Path(d) for d in folders]


def report(out: Path | list[Path], reference_dir: Path | list[Path], reference: str = "max-view-distance",
           start: int = 4, ours_word: str = PRESET.stem) -> dict:
    """The oracle's missions in ``out`` (one output of this script, or several) paired
    against ``reference``'s results in ``reference_dir`` (an ``eval planners`` output with the
    same settings, or several): the PSNR difference at every number of views and over the
    mission (the mean over the numbers of views from ``start``)."""
    ours, theirs = {}, {}
    for d in _dirs(out):
        ours.update(mission_psnr(d / "results", ours_word))
    for d in _dirs(reference_dir):
        theirs.update(mission_psnr(d / "results", reference))
    keys = sorted(set(ours) & set(theirs))
    if not keys:
        raise SystemExit(f"no pair of the oracle's missions in {', '.join(map(str, _dirs(out)))} and the {reference} "
                         f"missions of {', '.join(map(str, _dirs(reference_dir)))} has the same object, seed and test views")
    n = np.array(ours[keys[0]][0])
    a = np.array([ours[k][1] for k in keys])
    b = np.array([theirs[k][1] for k in keys])
    rows = {int(v): paired_difference(a[:, j], b[:, j]) for j, v in enumerate(n)}
    rows["mission"] = paired_difference(a[:, n >= start].mean(1), b[:, n >= start].mean(1))
    print(f"gain oracle minus {reference}, PSNR [dB], {len(keys)} pairs: mean [95 % interval] (wins/pairs)")
    for k, d in rows.items():
        print(f"  {k}: {d.mean:+.2f} [{d.lo:+.2f}, {d.hi:+.2f}] ({d.wins}/{d.pairs})")
    return {str(k): d.to_dict() for k, d in rows.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", nargs="+", required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--budget", type=int, default=20)
    ap.add_argument("--test-views", type=int, default=20)
    ap.add_argument("--resolution", type=int, nargs=2, default=[24, 24])
    ap.add_argument("--eval-every", type=int, default=4)
    ap.add_argument("--eval-from", type=int, default=4)
    ap.add_argument("--oracle-views", type=int, default=24)
    ap.add_argument("--oracle-resolution", type=int, nargs=2, default=[16, 16])
    ap.add_argument("--screen", type=int, default=5, help="candidates screened by each of the two scores")
    ap.add_argument("--screen-elevation", action="store_true",
                    help="screen the --screen highest candidates as well")
    ap.add_argument("--on-test-views", action="store_true",
                    help="score the gain on the evaluation's own test views (--oracle-views and --oracle-resolution "
                         "then must be --test-views and --resolution): the ceiling of a greedy choice on the metric")
    ap.add_argument("--references-without-arm", action="store_true",
                    help="leave the arm's pixels of the references out, in the oracle's renders and in the evaluation "
                         "(as `eval planners --references-without-arm`)")
    ap.add_argument("--follow", choices=sorted(FOLLOWED),
                    help="score the screened candidates but take this planner's choice (its own states)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--pair-with", type=Path, nargs="+",
                    help="`arm-nbv eval planners` outputs with the same settings: print the oracle paired against their "
                         "--pair-reference missions")
    ap.add_argument("--pair-reference", default="max-view-distance",
                    help="the planner of --pair-with to pair against (its preset's name or file stem)")
    ap.add_argument("--also", type=Path, nargs="+", default=[],
                    help="earlier outputs of this script whose oracle missions join --out's in the pairing")
    a = ap.parse_args()
    if a.on_test_views:
        a.oracle_views, a.oracle_resolution = a.test_views, a.resolution
    torch.set_num_threads(1)
    out = Path(a.out)
    (out / "results").mkdir(parents=True, exist_ok=True)
    log: list = []
    oracles: list = []
    original_init = mission_module.Mission.__init__

    def init(self, config, *args, **kwargs):
        original_init(self, config, *args, **kwargs)
        if config.planner.name == preset.stem:
            self.planner = GainOracle(self, a.oracle_views, a.screen, tuple(a.oracle_resolution), log,
                                      a.on_test_views, a.screen_elevation, a.references_without_arm,
                                      follow=a.follow is not None)
            oracles.append(self.planner)

    preset = FOLLOWED[a.follow] if a.follow else PRESET
    mission_module.Mission.__init__ = init
    specs = mission_specs(a.objects, ["ur5"], [str(preset)], a.seeds, a.budget, test_views=a.test_views,
                          resolution=tuple(a.resolution), eval_every=a.eval_every, eval_from=a.eval_from,
                          references_without_arm=a.references_without_arm)
    for spec in specs:
        path = out / "results" / f"{spec.id}.json"
        if path.exists():
            continue
        start = len(log)
        result = PlannerMission()(spec)
        for o in oracles:
            o.close()
        oracles.clear()
        path.write_text(json.dumps({"id": spec.id, "spec": spec.to_dict(), "result": result, "status": "ok"}))
        with open(out / "candidates.jsonl", "a") as f:
            for line in log[start:]:
                f.write(json.dumps(line) + "\n")
        final = finite_mean(result["psnr"][-1])
        print(json.dumps({"object": spec.object, "seed": spec.seed, "psnr_final": round(float(final), 3),
                          "mission_s": result["timings_s"]["mission"]}), flush=True)
    if a.pair_with is not None:
        print(json.dumps(report([out, *a.also], a.pair_with, a.pair_reference, ours_word=preset.stem)))


if __name__ == "__main__":
    main()
