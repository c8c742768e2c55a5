"""``python -m certipose.selftrain.experiment``: the paper's self-training experiment (§VI-D:
Fig. 1, Fig. 6, Tables I–II) on datasets made by ``certipose synth``, regenerating
``docs/SELF_TRAINING.md`` and its SVG plots.

Data (one ``certipose synth`` call each; objects resting upright on a table):

- *sim* — pre-training: the ideal sensor (exact depth) and perfect masks, labelled;
- *real-train* — self-training: the structured-light sensor (σ_z = a·z², missing depth at
  edges, flying pixels) and the bleeding detector (masks that leak into neighbours and miss
  chunks); its labels are read only by the supervised baseline;
- *real-test* — evaluation: like real-train with another seed.

Conditions per object, all from the same pre-trained pair of estimators (KeypointNet: point
cloud + robust centroid + robust pooling; PoseCNN: depth/mask crop): *sim-only*;
*self-trained* (the engine's loss, corrector on); *self-trained without corrector* (Δ = 0, the
bootstrapping ablation; ``--no-ablation`` skips it, about a third of the run's time);
*supervised on real* (real-train's labels, same number of steps: the upper reference).

``OUT/results.json`` is rewritten after every object (``"complete": false`` until the last), so
a run stopped part-way keeps the objects it finished and ``--report-only`` can report them.
"""

from __future__ import annotations

import argparse
import copy
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Dict, List

import numpy as np
import torch

from .. import Engine, bop
from . import SelfTrainConfig, default_estimators, evaluate, pretrain, prepare, reproducible, self_train, supervise
from . import augment
from .loop import add_label_args, weight_arg
from .svg import line_plot

CONDITIONS = ["sim-only", "self-trained", "self-trained, no corrector", "supervised on real", "supervised on real, augmented"]
ABLATION = "self-trained, no corrector"


def conditions(r: Dict) -> List[str]:
    """The conditions one object's results hold (the ablation is absent under ``--no-ablation``)."""
    return [c for c in CONDITIONS if c in r["summary"]]


def find_certipose(given: str | None) -> str:
    if given:
        return given
    for c in [shutil.which("certipose"), "target/release/certipose"]:
        if c and Path(c).exists():
            return c
    raise ValueError("--certipose: no certipose binary on PATH or in target/release (cargo build --release)")


def synth(binary: str, out: Path, seed: int, scenes: int, images: int, sensor: str, detector: str, split: str,
          size: tuple = ()) -> None:
    """Writes split ``split`` of dataset ``out`` (kept when it exists: reruns reuse the data).
    The split is written to a temporary dataset and moved in whole, so an interrupted run
    never leaves a partial one behind."""
    if (out / split).is_dir():
        return
    tmp = out.parent / f".{out.name}.{split}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    cmd = [binary, "synth", "--out", str(tmp), "--seed", str(seed), "--scenes", str(scenes), "--images", str(images),
           "--sensor", sensor, "--detector", detector, "--upright", "--split", split, "--sigmas", "0.3"]
    if size:
        w, h = size
        cmd += ["--width", str(w), "--height", str(h), "--focal", str(600 * w // 640)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "models").is_dir():
        (tmp / "models").rename(out / "models")
    (tmp / "synth_info.json").rename(out / f"synth_info_{split}.json")
    (tmp / split).rename(out / split)
    shutil.rmtree(tmp)


def smooth(xs: List[float], w: int) -> List[float]:
    out, acc = [], []
    for x in xs:
        acc.append(x)
        if len(acc) > w:
            acc.pop(0)
        out.append(float(np.mean(acc)))
    return out


def cdf(errors: np.ndarray, d: float, upto: float = 0.1, n: int = 51):
    xs = np.linspace(0, upto, n)
    return list(xs), [100 * float((errors < x * d).mean()) if len(errors) else 0.0 for x in xs]


def _rotated(r: np.ndarray, degrees: float, rng: np.random.Generator) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.radians(degrees)
    return ((np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k) @ r).astype(np.float32)


def certificate_check(engine: Engine, test, cert: Dict[str, float], seed: int = 0) -> Dict[str, float]:
    """How the certificate thresholds behave on the real-test masks: the fraction of ground-truth
    poses certified at the default and at the chosen thresholds, and of poses rotated by 20°."""
    rng = np.random.default_rng(seed)
    wrong = np.stack([_rotated(r, 20.0, rng) for r in test.gt_R])
    out = {}
    default = {"kind": "depth"} if cert.get("kind") == "depth" else None
    for name, params in [("default", default), ("chosen", cert)]:
        depth = test.depth if params and params.get("kind") == "depth" else None
        gt = engine.certify(test.gt_R, test.gt_t, test.points, test.masks, test.K, test.obj_ids, params=params, depth=depth)
        off = engine.certify(wrong, test.gt_t, test.points, test.masks, test.K, test.obj_ids, params=params, depth=depth)
        out[f"gt_{name}"] = 100 * float(np.mean(gt["oc"]))
        out[f"rotated20_{name}"] = 100 * float(np.mean(off["oc"]))
    return out


def save(results: Dict, out: Path) -> None:
    """Write ``results.json`` whole or not at all (a stopped run never leaves half a file)."""
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "results.json.tmp"
    tmp.write_text(json.dumps(results, indent=1, default=_json_default))
    tmp.replace(out / "results.json")


def run(args, command: str = "") -> Dict:
    t_start = time.monotonic()
    reproducible(args.seed, args.threads)
    out = args.out
    data_dir = out / "data"
    binary = find_certipose(args.certipose)
    sizes = dict(sim=(args.sim_scenes, 8), train=(args.real_scenes, 8), test=(args.test_scenes, 8))
    synth(binary, data_dir / "sim", args.seed + 1, *sizes["sim"], "ideal", "perfect", "train")
    real_size = tuple(int(x) for x in args.real_size.split("x")) if args.real_size else ()
    synth(binary, data_dir / "real", args.seed + 2, *sizes["train"], args.real_sensor, args.real_detector, "train", real_size)
    synth(binary, data_dir / "real", args.seed + 3, *sizes["test"], args.real_sensor, args.real_detector, "test", real_size)
    engine = Engine(data_dir / "sim" / "models", backend=args.backend)
    # The pair: how estimates are corrected and certified, in the loss and in evaluation.
    cert = {"kind": "depth"} if args.certificate == "depth" else {"p_3d": args.p_3d, "tau_2d": args.tau_2d}
    cert |= json.loads(args.certificate_params)
    pair = SelfTrainConfig(method=args.method, certificate=cert, turns=args.turns)
    objects = args.objects
    load = lambda d, split, masks, gt: bop.load_observations(d, split, masks=masks, max_points=args.max_points, seed=args.seed, obj_ids=objects, with_gt=gt)
    sim = load(data_dir / "sim", "train", "mask_visib", True)
    real = load(data_dir / "real", "train", "mask_detected", False)
    real_labels = load(data_dir / "real", "train", "mask_detected", True)
    test = load(data_dir / "real", "test", "mask_detected", True)
    results: Dict = {"command": command, "backend_name": engine.device, "certificate_check": certificate_check(engine, test, cert, args.seed), "objects": {}, "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()} | {"certipose": binary}}
    for obj in objects:
        pick = lambda o: o.subset(np.flatnonzero(o.obj_ids == obj))
        sd, rd = prepare(pick(sim), engine, obj, seed=args.seed), prepare(pick(real), engine, obj, seed=args.seed)
        rl, td = prepare(pick(real_labels), engine, obj, seed=args.seed), prepare(pick(test), engine, obj, seed=args.seed)
        torch.manual_seed(args.seed)
        base = default_estimators(sd)
        t0 = time.monotonic()
        pretrain(base, sd, epochs=args.pretrain_epochs, seed=args.seed, progress=not args.quiet, device=args.device)
        t_pre = time.monotonic() - t0
        runs: Dict[str, Dict] = {}
        evals = {}
        evals["sim-only"] = evaluate(engine, base, td, config=pair, device=args.device)
        curves: Dict[str, list] = {}
        # Without the corrector: Δ = 0, the pose is the Kabsch fit of the outputs (Naive).
        todo = [("self-trained", args.method)] + ([] if args.no_ablation else [(ABLATION, "naive")])
        for name, method in todo:
            est = copy.deepcopy(base)
            config = SelfTrainConfig(iterations=args.iterations, batch_size=args.batch_size, lr=args.lr, method=method,
                                     certificate=cert, checkpoint_every=0, eval_every=args.eval_every, seed=args.seed,
                                     augment=args.augment, weight=args.weight, pseudo_label=args.pseudo_label,
                                     refresh_every=args.refresh_every, pseudo_label_pick=args.pseudo_label_pick,
                                     turns=args.turns, sim_replay=args.sim_replay)
            ev = lambda: evaluate(engine, est, td, config=pair, device=args.device).summary()
            t0 = time.monotonic()
            log = self_train(engine, est, rd, config, out=out / "runs" / f"obj_{obj:06d}" / name.replace(", ", "_").replace(" ", "_"),
                             evaluator=ev, progress=not args.quiet, device=args.device, labelled=sd)
            runs[name] = {"seconds": time.monotonic() - t0}
            curves[name] = log
            evals[name] = evaluate(engine, est, td, config=pair, device=args.device)
        supervised = [("supervised on real", None)] + ([("supervised on real, augmented", args.augment)] if args.supervised_augment else [])
        for name, terms in supervised:
            est = copy.deepcopy(base)
            t0 = time.monotonic()
            ev = lambda: evaluate(engine, est, td, config=pair, device=args.device).summary()
            curves[name] = []
            supervise(est, rl, steps=args.iterations, batch_size=args.batch_size, lr=args.supervised_lr, seed=args.seed,
                      progress=not args.quiet, label=name.replace(" on real", ""), device=args.device, augment=terms,
                      evaluator=ev, eval_every=args.eval_every, callback=curves[name].append)
            runs[name] = {"seconds": time.monotonic() - t0}
            evals[name] = evaluate(engine, est, td, config=pair, device=args.device)
        have = [c for c in CONDITIONS if c in evals]
        results["objects"][obj] = {
            "labels": [type(e).__name__ for e in base],
            "counts": {"sim": len(sd), "real_train": len(rd), "real_test": len(td)},
            "pretrain_seconds": t_pre,
            "runs": runs,
            "summary": {c: evals[c].summary() for c in have},
            "curves": {c: [{k: r[k] for k in r} for r in curves[c]] for c in curves},
            "cdf": {c: cdf(evals[c].adds_ensemble, evals[c].diameter) for c in have},
            "cdf_members": {c: [cdf(a, evals[c].diameter) for a in evals[c].adds] for c in have},
        }
        results["seconds"] = time.monotonic() - t_start
        save(results | {"complete": obj == objects[-1]}, out)
    results["seconds"] = time.monotonic() - t_start
    results["complete"] = True
    return results


def _fmt(x: float) -> str:
    return "–" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x:.1f}"


def _windows(log: List[dict], w: int):
    """The ensemble's certified fraction (%) over the first and the last ``w`` rows; a teacher
    run's (``refresh_every``) last is that of its trained estimators (``certified_ensemble_after``)."""
    first = np.mean([r["certified_ensemble"] for r in log[:w]]) * 100
    last = np.mean([r["certified_ensemble"] for r in log[-w:]]) * 100
    if log and "certified_ensemble_after" in log[-1]:
        last = log[-1]["certified_ensemble_after"] * 100
    return first, last


def write_report(results: Dict, report: Path, plots: Path, command: str) -> None:
    plots.mkdir(parents=True, exist_ok=True)
    rel = lambda p: Path(p).relative_to(report.parent).as_posix() if Path(p).is_relative_to(report.parent) else str(p)
    p3, t2 = results["settings"]["p_3d"], results["settings"]["tau_2d"]
    cc = results["certificate_check"]
    lines = [
        "# Ensemble self-training (issue 9, docs/ARCHITECTURE.md §14)",
        "",
        "Generated by",
        "",
        f"    {command}",
        "",
        f"in {results['seconds'] / 60:.1f} min on this machine ({results['backend_name']}). "
        f"Corrector and certificate, in the loss and in evaluation: `{results['settings'].get('method', 'robust')}` + "
        f"`{results['settings'].get('certificate', 'paper')}`. "
        "Datasets from `certipose synth` (objects upright on a table): *sim* = ideal sensor + perfect "
        "masks (pre-training, labelled); *real-train* / *real-test* = structured-light sensor "
        "(σ_z = a·z², edge dropouts, flying pixels) + the leaky detector's masks (they bleed into "
        "neighbours and miss chunks: mean wrong-pixel fraction about 0.37; self-training without "
        "labels / evaluation). "
        + (f"Certificate: the depth certificate at its defaults"
           + (f" but `{results['settings']['certificate_params']}`"
              if results["settings"].get("certificate_params", "{}") != "{}" else "")
           + ", its noise estimated from the depth images: it "
           f"certifies {cc['gt_chosen']:.0f}% of the *ground-truth* poses of real-test, and the same poses "
           f"rotated by 20° pass {cc['rotated20_chosen']:.1f}% of the time. Without the corrector "
           "(the dashed curves and the no-corrector row) the outputs are the Kabsch fit of the "
           "estimators' keypoints (Naive). "
           if results["settings"].get("certificate") == "depth" else
           f"Certificates at p = {p3:g}, τ2D = {t2:g} instead of 0.9/0.9: with these "
           f"masks 0.9/0.9 certifies {cc['gt_default']:.0f}% of the *ground-truth* poses of real-test "
           f"({p3:g}/{t2:g}: {cc['gt_chosen']:.0f}%), and the same poses rotated by 20° pass "
           f"{cc['rotated20_default']:.1f}% / {cc['rotated20_chosen']:.1f}% of the time. The paper likewise "
           "sets its thresholds per object (its Table 5). ")
        + _loss_sentence(results["settings"])
        + (f"Self-training adds the augmented-input term (`--augment '{json.dumps(results['settings']['augment'])}'`): the "
           "estimators' outputs on copies of each batch cut away and bled onto another observation's points, pulled toward "
           "the ensemble's certified corrected estimates of the observations as they are. "
           if results["settings"].get("augment") is not None else "")
        + "Estimators: KeypointNet (point cloud → 3D keypoints, GNC-TLS robust "
        "centroid, trainable robust pooling; the RKN role) and PoseCNN (depth/mask crop → pose; the "
        "CosyPose role), pre-trained on sim, then per condition. Ensemble output: the first certified "
        "estimate in preference order (PoseCNN first), else PoseCNN's corrected one. AUC is the VOCap AUC of ADD-S "
        "at 0.1·D in %, on real-test; *certified-only* is the AUC over the certified outputs alone.",
        "",
    ]
    agg: Dict[str, Dict[str, List[float]]] = {}
    for obj, r in results["objects"].items():
        c = r["counts"]
        lines += [f"## obj_{int(obj):06d}", "",
                  f"{c['sim']} sim, {c['real_train']} real-train, {c['real_test']} real-test observations; "
                  f"pre-training {r['pretrain_seconds']:.0f} s, self-training "
                  f"{r['runs']['self-trained']['seconds']:.0f} s.", "",
                  f"| condition | {r['labels'][0]} raw | {r['labels'][0]} corrected | {r['labels'][1]} raw | {r['labels'][1]} corrected | ensemble | ensemble certified-only | certified {r['labels'][0]} / {r['labels'][1]} / ensemble % |",
                  "|---|---|---|---|---|---|---|---|"]
        for cond in conditions(r):
            s = r["summary"][cond]
            for k, v in s.items():
                agg.setdefault(cond, {}).setdefault(k, []).append(v)
            lines.append(
                f"| {cond} | {_fmt(s['auc_raw_0'])} | {_fmt(s['auc_0'])} | {_fmt(s['auc_raw_1'])} | {_fmt(s['auc_1'])} | "
                f"{_fmt(s['auc_ensemble'])} | {_fmt(s['auc_certified_ensemble'])} | "
                f"{_fmt(s['certified_0'])} / {_fmt(s['certified_1'])} / {_fmt(s['certified_ensemble'])} |")
        scored = [(cond, r["summary"][cond]) for cond in conditions(r) if "auc_ensemble_scored" in r["summary"][cond]]
        if scored:
            lines += ["", "Ensemble AUC when it takes, among the certified estimates, the one whose certificate agrees "
                      "best (frac3d · ratio2d) instead of the first in preference order: "
                      + "; ".join(f"{cond} {_fmt(s['auc_ensemble_scored'])} (first certified: {_fmt(s['auc_ensemble'])})" for cond, s in scored) + "."]
        lines.append("")
        name = f"obj_{int(obj):06d}"
        # Certified fraction over iterations (training batches, smoothed).
        series, dashed = [], []
        w = max(1, len(r["curves"]["self-trained"]) // 20)
        ablated = [(ABLATION, True)] if ABLATION in r["curves"] else []
        for cond, dash in [("self-trained", False)] + ablated:
            log = r["curves"][cond]
            it = [row["iteration"] for row in log]
            tag = "" if not dash else " (no corrector)"
            series.append((f"ensemble{tag}", it, smooth([100 * row["certified_ensemble"] for row in log], w)))
            dashed.append(dash)
            for k, label in enumerate(r["labels"]):
                series.append((f"{label}{tag}", it, smooth([100 * row["certified"][k] for row in log], w)))
                dashed.append(dash)
        p = plots / f"{name}_certified.svg"
        p.write_text(line_plot(series, f"{name}: certified fraction while self-training", "iteration", "% certified (batch, smoothed)", ylim=(0, 100), dashed=dashed))
        # AUC over iterations.
        series, dashed = [], []
        # Supervision's curve (runs since 2026-12-25 record it) dashed beside self-training's.
        supervised = [("supervised on real", True)] if r["curves"].get("supervised on real") else []
        for cond, dash in [("self-trained", False)] + ablated + supervised:
            log = [row for row in r["curves"][cond] if "eval" in row]
            it = [0] + [row["iteration"] for row in log]
            s0 = r["summary"]["sim-only"]
            tag = "" if not dash else (" (supervised)" if cond == "supervised on real" else " (no corrector)")
            series.append((f"ensemble{tag}", it, [s0["auc_ensemble"]] + [row["eval"]["auc_ensemble"] for row in log]))
            dashed.append(dash)
            if cond == "supervised on real":
                continue
            for k, label in enumerate(r["labels"]):
                series.append((f"{label}{tag}", it, [s0[f"auc_{k}"]] + [row["eval"][f"auc_{k}"] for row in log]))
                dashed.append(dash)
        q = plots / f"{name}_auc.svg"
        q.write_text(line_plot(series, f"{name}: AUC@0.1D on real-test while self-training", "iteration", "AUC (%)", ylim=(0, 100), dashed=dashed))
        # ADD-S CDFs.
        series = [(cond, *r["cdf"][cond]) for cond in conditions(r)]
        series += [(f"self-trained {label}", *r["cdf_members"]["self-trained"][k]) for k, label in enumerate(r["labels"])]
        cd = plots / f"{name}_adds_cdf.svg"
        cd.write_text(line_plot(series, f"{name}: ADD-S CDF on real-test (ensemble unless named)", "ADD-S threshold (fraction of D)", "% below", ylim=(0, 100), dashed=[False] * len(conditions(r)) + [True, True]))
        lines += [f"![certified]({rel(p)}) ![auc]({rel(q)}) ![cdf]({rel(cd)})", ""]

    mean = {c: {k: float(np.nanmean(v)) for k, v in d.items()} for c, d in agg.items()}
    st, sup, so = mean["self-trained"], mean["supervised on real"], mean["sim-only"]
    firsts, lasts = zip(*[_windows(r["curves"]["self-trained"], max(1, len(r["curves"]["self-trained"]) // 10)) for r in results["objects"].values()])
    ablated = all(ABLATION in r["curves"] for r in results["objects"].values())
    if ablated:
        nc = mean[ABLATION]
        nfirsts, nlasts = zip(*[_windows(r["curves"][ABLATION], max(1, len(r["curves"]["self-trained"]) // 10)) for r in results["objects"].values()])
    verdict = lambda ok: "**reproduced**" if ok else "**not reproduced**"
    members = max(st["auc_0"], st["auc_1"])
    lines += [
        "## Against the paper (means over the objects above)", "",
        "| claim (paper) | here | verdict |", "|---|---|---|",
        f"| the certified fraction rises during self-training (Fig. 1: 19% → 80%) | ensemble, training batches: {np.mean(firsts):.0f}% → {np.mean(lasts):.0f}%; on real-test {so['certified_ensemble']:.0f}% → {st['certified_ensemble']:.0f}% | {verdict(np.mean(lasts) > np.mean(firsts) + 5)} |",
        f"| self-training improves on sim-only training | ensemble AUC {so['auc_ensemble']:.1f} → {st['auc_ensemble']:.1f} | {verdict(st['auc_ensemble'] > so['auc_ensemble'] + 1)} |",
        f"| the self-trained ensemble matches supervised training on real labels (Tables I–II; goal here: within 5 points) | {st['auc_ensemble']:.1f} vs {sup['auc_ensemble']:.1f} | {verdict(st['auc_ensemble'] >= sup['auc_ensemble'] - 5)} |",
        f"| the ensemble is ahead of every self-trained member (corrected) | {st['auc_ensemble']:.1f} vs best member {members:.1f} | {verdict(st['auc_ensemble'] >= members)} |",
        f"| certified outputs are more accurate than all outputs | certified-only {st['auc_certified_ensemble']:.1f} vs all {st['auc_ensemble']:.1f} | {verdict(st['auc_certified_ensemble'] > st['auc_ensemble'])} |",
        f"| self-training improves on sim-only, per object (ensemble AUC sim-only → self-trained → supervised) | "
        + "; ".join(f"obj {int(o)}: {r['summary']['sim-only']['auc_ensemble']:.1f} → {r['summary']['self-trained']['auc_ensemble']:.1f} → {r['summary']['supervised on real']['auc_ensemble']:.1f}" for o, r in results["objects"].items())
        + f" | {verdict(all(r['summary']['self-trained']['auc_ensemble'] > r['summary']['sim-only']['auc_ensemble'] for r in results['objects'].values()))} on every object |",
    ]
    if ablated:
        lines.append(f"| the corrector is needed to bootstrap (without it, fewer certified, less gain) | no corrector: certified {np.mean(nfirsts):.0f}% → {np.mean(nlasts):.0f}%, AUC {nc['auc_ensemble']:.1f} | {verdict(nc['auc_ensemble'] < st['auc_ensemble'] and np.mean(nlasts) < np.mean(lasts))} |")
    else:
        lines.append("| the corrector is needed to bootstrap | not run (`--no-ablation`) | – |")
    if not results.get("complete", True):
        lines += ["", f"The run stopped after {len(results['objects'])} object(s); the rows above are the objects it finished."]
    lines += [""]
    report.write_text("\n".join(lines))



def _loss_sentence(settings: dict) -> str:
    """What the self-training loss adds to the paper's L_self and L_sup, from a run's settings
    (runs from before ``--weight``/``--pseudo-label`` existed used λ = 1, ν = 0)."""
    w, nu = settings.get("weight", 1.0), settings.get("pseudo_label", 0.0)
    pick = {"first": "the first certified estimate", "scored": "the certified estimate whose certificate agrees best"}[
        settings.get("pseudo_label_pick", "first")]
    r = settings.get("refresh_every", 0)
    if r:
        return (f"Self-training loss: the pseudo-label term alone (ν = {nu:g}), toward a teacher's labels refreshed every {r} "
                "iterations: the whole unlabeled set corrected and certified by the estimators as they were, each "
                f"observation with a certified estimate labelled with {pick}'s corrected keypoints. ")
    terms = ([f"the pseudo-label term (ν = {nu:g}: every estimator pulled toward {pick}'s corrected keypoints, "
              "per observation)"] if nu else []) + \
            ([f"the authors' correction term (λ = {w:g}: each estimate pulled toward its own correction, certified or not)"] if w else [])
    return ("Self-training loss: the paper's L_self and L_sup" + ("" if not terms else " plus " + " and ".join(terms)) + ". ")

def seed_summary(runs: List[Dict]) -> List[str]:
    """A markdown table over several seeds' ``results.json`` (same pair, same settings but the
    seed): per object, mean ± spread (half the range, max − min over 2) of the certified
    fraction of the training batches (first → last tenth of the iterations), the ensemble AUC
    sim-only → self-trained, supervised-on-real, and the self-trained − supervised gap with
    the seeds on which self-training beat supervision."""
    def ms(xs):
        xs = np.asarray(xs, float)
        return f"{xs.mean():.1f} ± {(xs.max() - xs.min()) / 2:.1f}"
    seeds = [r["settings"]["seed"] for r in runs]
    # The models' names where models_info.json has them (the bundled models do).
    info = Path(runs[0]["settings"]["out"]) / "data" / "sim" / "models" / "models_info.json"
    names = {k: v.get("name", "").replace("_", " ") for k, v in json.loads(info.read_text()).items()} if info.exists() else {}
    objs = sorted(runs[0]["objects"], key=int)
    aug = all("supervised on real, augmented" in o["summary"] for r in runs for o in r["objects"].values())
    lines = [f"| object | certified first → last (%) | ensemble AUC sim-only → self-trained | supervised on real | self-trained − supervised (seeds above 0) |"
             + (" supervised on real, augmented |" if aug else ""),
             "|---|---|---|---|---|" + ("---|" if aug else "")]
    rows = {k: [] for k in ("first", "last", "sim", "self", "sup") + (("sup_aug",) if aug else ())}
    for obj in objs + ["mean"]:
        vals = {k: [] for k in rows}
        for r in runs:
            picks = r["objects"].values() if obj == "mean" else [r["objects"][obj]]
            per = {k: [] for k in rows}
            for o in picks:
                log = o["curves"]["self-trained"]
                first, last = _windows(log, max(1, len(log) // 10))
                per["first"].append(first)
                per["last"].append(last)
                per["sim"].append(o["summary"]["sim-only"]["auc_ensemble"])
                per["self"].append(o["summary"]["self-trained"]["auc_ensemble"])
                per["sup"].append(o["summary"]["supervised on real"]["auc_ensemble"])
                if aug:
                    per["sup_aug"].append(o["summary"]["supervised on real, augmented"]["auc_ensemble"])
            for k in rows:
                vals[k].append(float(np.mean(per[k])))
        gap = np.asarray(vals["self"]) - np.asarray(vals["sup"])
        label = "mean" if obj == "mean" else f"{obj} {names.get(obj, '')}".strip()
        lines.append(f"| {label} | {ms(vals['first'])} → {ms(vals['last'])} | {ms(vals['sim'])} → {ms(vals['self'])} | "
                     f"{ms(vals['sup'])} | {ms(gap)} ({int((gap > 0).sum())} of {len(gap)}) |"
                     + (f" {ms(vals['sup_aug'])} |" if aug else ""))
    lines.append("")
    lines.append(f"Seeds {', '.join(str(x) for x in seeds)}; each seed also draws its own datasets (synth seeds SEED+1..SEED+3).")
    return lines


def _json_default(o):
    return str(o) if isinstance(o, Path) else float(o)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m certipose.selftrain.experiment", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("runs/self_training"), help="datasets, runs and results.json")
    p.add_argument("--report", type=Path, default=Path("docs/SELF_TRAINING.md"))
    p.add_argument("--plots", type=Path, default=Path("docs/self_training"))
    p.add_argument("--certipose", default=None, help="the certipose binary (default: PATH, then target/release)")
    p.add_argument("--objects", type=lambda s: [int(x) for x in s.split(",")], default=[2, 4])
    p.add_argument("--sim-scenes", type=int, default=100)
    p.add_argument("--real-scenes", type=int, default=40)
    p.add_argument("--test-scenes", type=int, default=20)
    p.add_argument("--max-points", type=int, default=2000)
    p.add_argument("--pretrain-epochs", type=int, default=40)
    p.add_argument("--iterations", type=int, default=400)
    p.add_argument("--batch-size", type=int, default=20)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--supervised-lr", type=float, default=3e-4)
    p.add_argument("--eval-every", type=int, default=100)
    p.add_argument("--p-3d", type=float, default=0.8, help="3D certificate: fraction of explained points needed")
    p.add_argument("--tau-2d", type=float, default=0.8, help="2D certificate: mask coverage needed")
    p.add_argument("--real-sensor", default="structured-light", help="certipose synth --sensor of real-train and real-test")
    p.add_argument("--real-detector", default="leaky", help="certipose synth --detector of real-train and real-test")
    p.add_argument("--real-size", default=None, help="WxH of real-train and real-test (e.g. 640x480; default: synth's 320x240)")
    p.add_argument("--method", choices=["robust", "multistart"], default="multistart",
                   help="the corrector in the loss and in evaluation")
    p.add_argument("--certificate", choices=["paper", "depth"], default="depth",
                   help="the certificate in the loss and in evaluation (depth: --p-3d/--tau-2d unused)")
    p.add_argument("--certificate-params", default="{}", metavar="JSON",
                   help="certificate parameters over the defaults (the keys of --config's certificate section), "
                        "e.g. '{\"mask_band_px\": 0}'")
    p.add_argument("--augment", type=augment.parse_arg, default="none", metavar="JSON|none",
                   help="self-training's augmented-input term (SelfTrainConfig.augment): the fields of "
                        "certipose.selftrain.augment.Augment over its defaults ('{}': the defaults), or none (default: off)")
    p.add_argument("--weight", type=weight_arg, default=0.0,
                   help="λ of the authors' correction term in self-training (SelfTrainConfig.weight; default 0)")
    p.add_argument("--pseudo-label", type=weight_arg, default=1.0,
                   help="ν of the pseudo-label term in self-training (SelfTrainConfig.pseudo_label; default 1; "
                        "--weight 1 --pseudo-label 0 is the authors' loss)")
    add_label_args(p)
    p.add_argument("--sim-replay", type=weight_arg, default=0.0,
                   help="μ of self-training's replay of the synthetic (pre-training) set (SelfTrainConfig.sim_replay; default 0: off)")
    p.add_argument("--supervised-augment", action="store_true",
                   help="also run supervised-on-real with the same augmented-input term (condition 'supervised on real, augmented')")
    p.add_argument("--backend", choices=["auto", "gpu", "cpu"], default="auto")
    p.add_argument("--seed", type=int, default=0, help="seeds the data (synth seeds SEED+1..SEED+3), the weights and the batches")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads (fixed: results depend on the thread count)")
    p.add_argument("--device", default="cpu", help="torch device of the estimators (e.g. cuda)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--no-ablation", action="store_true",
                   help="skip the self-training run without the corrector (the bootstrapping ablation; about a third of the time)")
    p.add_argument("--report-only", action="store_true", help="rewrite the report and plots from OUT/results.json")
    p.add_argument("--seed-summary", type=Path, nargs="+", default=None, metavar="RESULTS_JSON",
                   help="print the mean ± spread table over these runs' results.json (one per seed) and exit")
    args = p.parse_args(argv)
    try:
        if not isinstance(json.loads(args.certificate_params), dict):
            raise ValueError("not a JSON object")
    except ValueError as e:
        p.error(f"--certificate-params: {e}")
    if args.supervised_augment and args.augment is None:
        p.error("--supervised-augment: needs the augmented-input term (not --augment none)")
    if args.seed_summary:
        print("\n".join(seed_summary([json.loads(Path(r).read_text()) for r in args.seed_summary])))
        return 0
    command = "python -m certipose.selftrain.experiment " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.report_only:
        results = json.loads((args.out / "results.json").read_text())
        write_report(results, args.report, args.plots, results.get("command", command.strip()))
        print(f"wrote {args.report} and {args.plots}/")
        return 0
    try:
        results = run(args, command.strip())
    except (ValueError, subprocess.CalledProcessError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    save(results, args.out)
    write_report(results, args.report, args.plots, command.strip())
    print(f"wrote {args.report} and {args.plots}/ ({results['seconds'] / 60:.1f} min)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
