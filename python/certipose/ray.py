"""``python -m certipose.ray correct``: ``certipose correct`` over a Ray cluster, one task per
shard, merged into the files of one unsharded run.

Each of the N shards (docs/SCALING.md) is one Ray task that runs the certipose binary::

    certipose correct --dataset D --predictions P... [options] --shard i/N --resume --out OUT/shards/shard_i

and streams its progress lines to the driver. Tasks are declared with ``max_retries`` and
``retry_exceptions=True``: a task whose worker died (node lost, OOM-killed, cancelled) or whose
binary exited with an error is run again, and thanks to ``--resume`` the retry continues from
the shard folder's journal (``certificates.jsonl.partial``) instead of starting over. When every
shard has finished, the driver runs ``certipose merge --out OUT OUT/shards/shard_*``, so that
``OUT`` holds exactly the files one ``certipose correct --out OUT`` run writes
(``corrected_<k>.csv``, ``ensemble.csv``, ``certificates.jsonl``, ``pseudo_labels/``),
byte for byte; there is no merged ``summary.json`` (its timings could not match anyway):
``OUT/ray_summary.json`` holds the shards' counts, attempts and times instead. ``OUT/shards/``
is kept (each shard's outputs, ``summary.json`` and ``shard_i.log``, the binary's output of
every attempt); delete it once the merged files are checked.

Every path (binary, dataset, predictions, ``OUT``) must be the same and visible on the driver
and on every Ray node: a shared filesystem. Nothing is copied between nodes.

Only the driver imports certipose's Python package; the task function is sent to the workers
by value, so a worker needs ``ray`` and the certipose binary, not this package. Ray is an
optional dependency: ``pip install 'certipose[ray]'``. Run this module with ``-m``
(``python -m certipose.ray``), never as a script path: a script's folder goes first on
``sys.path`` and ``import ray`` would then find this file instead of Ray.

Test hook (tests only, python/tests/test_ray.py): with ``CERTIPOSE_RAY_TEST_KILL=i`` in the
driver's environment, the first attempt of shard i runs slowly (``CERTIPOSE_TEST_BATCH_PAUSE_MS``,
300 ms unless set) and, once its journal holds a batch, kills its certipose process and its own
Ray worker process (``SIGKILL``, then ``os._exit``), as a lost node would.
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Union

__all__ = ["correct", "RayRun", "ShardResult", "RayCorrectError", "main"]

JOURNAL = "certificates.jsonl.partial"
TEST_KILL_ENV = "CERTIPOSE_RAY_TEST_KILL"
# Options of `certipose correct` that this module sets for every shard.
OWN_OPTIONS = ("--shard", "--out", "--resume", "--dataset", "--predictions")
ATTEMPT_HEADER = "=== certipose.ray attempt "
TAIL_LINES = 30

PathLike = Union[str, "os.PathLike[str]"]


class RayCorrectError(RuntimeError):
    """A Ray run that cannot start (bad inputs, non-empty output folder) or whose shard failed
    after its retries, or whose merge failed; the message names the cause."""


@dataclass
class ShardResult:
    """One shard's task, as it finished."""

    index: int
    dir: Path
    attempts: int  # runs of the task so far (1 = no retry), counted in shard_i.log
    seconds: float  # wall time of the attempt that finished
    host: str
    images: int
    resumed_images: Optional[int]  # images the attempt found done in the journal (None: fresh start)
    summary: Dict[str, Any] = field(default_factory=dict)


@dataclass
class RayRun:
    """A finished run: the merged files in ``out`` and the shards behind them."""

    out: Path
    outputs: List[Path]
    shards: List[ShardResult]
    seconds: float


def _import_ray():
    """The top-level ``ray`` package, or an ImportError telling how to install it."""
    try:
        import ray  # absolute import: the Ray package, not this module (run with -m)
    except ImportError as e:
        raise ImportError(
            "certipose.ray needs Ray, an optional dependency: pip install 'certipose[ray]' "
            f"(or pip install 'ray>=2.9'); importing ray failed: {e}"
        ) from e
    if not hasattr(ray, "remote"):
        raise ImportError(
            f"`import ray` found {getattr(ray, '__file__', ray)}, not Ray: run this module as "
            "`python -m certipose.ray`, not as a script path"
        )
    return ray


def find_binary(bin: Optional[PathLike] = None) -> str:
    """The certipose binary's absolute path: ``bin``, else $CERTIPOSE_BIN, else ``certipose`` on PATH."""
    given = bin if bin is not None else os.environ.get("CERTIPOSE_BIN")
    name = os.fspath(given) if given else "certipose"
    if os.sep in name or (os.altsep and os.altsep in name):
        p = Path(name).expanduser()
        if not p.is_file() or not os.access(p, os.X_OK):
            raise RayCorrectError(
                f"certipose binary not found: {p} is not an executable file "
                "(pass --bin PATH or set CERTIPOSE_BIN)"
            )
        return str(p.resolve())
    found = shutil.which(name)
    if found is None:
        raise RayCorrectError(
            f"certipose binary not found: no {name!r} on PATH "
            "(pass --bin PATH or set CERTIPOSE_BIN; `cargo build --release` builds target/release/certipose)"
        )
    return str(Path(found).resolve())


def _check_inputs(dataset: Path, predictions: Sequence[Path], out: Path, shards: int,
                  options: Sequence[str], resume: bool) -> None:
    if shards < 1:
        raise RayCorrectError(f"shards must be at least 1, got {shards}")
    if not predictions:
        raise RayCorrectError("no --predictions given")
    for opt in options:
        name = opt.split("=", 1)[0]
        if name in OWN_OPTIONS:
            raise RayCorrectError(f"option {name} is set by certipose.ray for every shard; leave it out")
    if not dataset.is_dir():
        raise RayCorrectError(f"dataset not found: {dataset} is not a folder")
    if "--models" not in [o.split("=", 1)[0] for o in options] and not (dataset / "models").is_dir():
        raise RayCorrectError(f"dataset {dataset} has no models/ folder (pass --models DIR)")
    for p in predictions:
        if not p.is_file():
            raise RayCorrectError(f"predictions file not found: {p}")
    if out.exists() and not out.is_dir():
        raise RayCorrectError(f"output folder {out} is a file")
    if out.is_dir() and any(out.iterdir()):
        if not resume:
            raise RayCorrectError(
                f"output folder {out} is not empty: pick a new folder, or pass --resume to "
                "continue an interrupted certipose.ray run into it"
            )
        if not (out / "shards").is_dir():
            raise RayCorrectError(f"--resume: {out} is not empty and has no shards/ folder of a certipose.ray run")
        wanted = {f"shard_{i}" for i in range(shards)}
        other = sorted(d.name for d in (out / "shards").iterdir() if d.is_dir() and d.name not in wanted)
        if other:
            raise RayCorrectError(
                f"--resume: {out / 'shards'} holds {other[0]}, not a shard of {shards}: "
                "resume with the same number of shards"
            )


def _batches_in(journal: Path) -> int:
    try:
        with open(journal, "rb") as f:
            return sum(1 for line in f if line.startswith(b'{"batch"'))
    except OSError:
        return 0


def _die_with_parent():
    """A preexec_fn (Linux): the certipose process gets SIGKILL when the task's worker dies, so
    that a retry never runs beside an orphan writing into the same shard folder."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        prctl = libc.prctl
    except (OSError, AttributeError):
        return None

    def preexec() -> None:
        prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG

    return preexec


def _run_shard(cmd: List[str], index: int, shards: int, shard_dir: str, threads: int, echo: bool,
               test_kill: bool) -> Dict[str, Any]:
    """The Ray task: one `certipose correct --shard index/shards --resume` run, its output
    appended to shard_<index>.log beside the shard folder and echoed to stderr (Ray forwards a
    worker's stderr to the driver). Raises RuntimeError with the output's tail on failure."""
    start = time.time()
    host = socket.gethostname()
    folder = Path(shard_dir)
    folder.parent.mkdir(parents=True, exist_ok=True)
    log_path = folder.parent / f"{folder.name}.log"
    attempt = 1
    if log_path.exists():
        with open(log_path, encoding="utf-8", errors="replace") as f:
            attempt += sum(1 for line in f if line.startswith(ATTEMPT_HEADER))
    env = dict(os.environ)
    # The CPU backend's threads: as many as the task's CPUs unless set (outputs do not depend on it).
    env.setdefault("RAYON_NUM_THREADS", str(threads))
    kill_now = test_kill and attempt == 1
    if kill_now:
        env.setdefault("CERTIPOSE_TEST_BATCH_PAUSE_MS", "300")
    tag = f"[shard {index}/{shards}]"
    tail: collections.deque = collections.deque(maxlen=TAIL_LINES)
    resumed: Optional[int] = None
    with open(log_path, "a", encoding="utf-8") as log:
        log.write(f"{ATTEMPT_HEADER}{attempt} on {host} (pid {os.getpid()}) ===\n")
        log.write("$ " + " ".join(cmd) + "\n")
        log.flush()
        if echo and attempt > 1:
            print(f"{tag} attempt {attempt} on {host}: resuming from {folder / JOURNAL}"
                  f" ({_batches_in(folder / JOURNAL)} batches journaled)", file=sys.stderr, flush=True)
        try:
            child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env,
                                     stdin=subprocess.DEVNULL, text=True, errors="replace", bufsize=1,
                                     preexec_fn=_die_with_parent())
        except OSError as e:
            raise RuntimeError(f"shard {index}/{shards} on {host}: cannot run {cmd[0]}: {e} "
                               "(the binary must exist at the same path on every Ray node)") from e
        if kill_now:
            def kill_after_a_batch() -> None:
                while child.poll() is None:
                    if _batches_in(folder / JOURNAL) >= 1:
                        log.write(f"=== certipose.ray test hook: killing attempt {attempt} ===\n")
                        log.flush()
                        child.send_signal(signal.SIGKILL)
                        child.wait()
                        os._exit(1)
                    time.sleep(0.01)

            threading.Thread(target=kill_after_a_batch, daemon=True).start()
        assert child.stdout is not None
        for line in child.stdout:
            line = line.rstrip("\n")
            log.write(line + "\n")
            log.flush()
            tail.append(line)
            if line.startswith("resumed: "):
                try:
                    resumed = int(line.split()[1])
                except (IndexError, ValueError):
                    pass
            if echo:
                print(f"{tag} {line}", file=sys.stderr, flush=True)
        rc = child.wait()
        log.write(f"(exit status {rc})\n")
    if rc != 0:
        how = f"killed by signal {-rc}" if rc < 0 else f"exit status {rc}"
        raise RuntimeError(
            f"shard {index}/{shards} (attempt {attempt}, on {host}): certipose correct failed, {how}; "
            f"log: {log_path}\n--- last lines of its output ---\n" + "\n".join(tail)
        )
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        summary = {}
    return {"index": index, "dir": str(folder), "attempts": attempt, "seconds": time.time() - start,
            "host": host, "images": int(summary.get("images", 0)), "resumed_images": resumed,
            "summary": summary}


def _log_tail(path: Path, lines: int = TAIL_LINES) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return "(no log)"
    return "\n".join(text[-lines:])


def correct(
    dataset: PathLike,
    predictions: "Sequence[PathLike] | PathLike",
    out: PathLike,
    *,
    shards: int,
    options: Sequence[str] = (),
    address: Optional[str] = None,
    workers: Optional[int] = None,
    max_retries: int = 3,
    bin: Optional[PathLike] = None,
    cpus_per_task: float = 1.0,
    gpus_per_task: float = 0.0,
    resume: bool = False,
    quiet: bool = False,
) -> RayRun:
    """``certipose correct`` of ``dataset`` in ``shards`` Ray tasks, merged into ``out``.

    Args:
        dataset: BOP dataset folder (``--dataset``), on a filesystem every Ray node sees.
        predictions: the estimators' BOP CSVs (``--predictions``, in preference order).
        out: output folder, empty or absent (with ``resume``: an interrupted run's). Receives the
            merged files, ``ray_summary.json`` and ``shards/`` (``shard_i/`` and ``shard_i.log``).
        shards: number of shards N; one Ray task each.
        options: further ``certipose correct`` options, passed to every shard as given (e.g.
            ``["--keypoints", "kp.json", "--method", "robust", "--backend", "cpu"]``); not
            ``--shard``, ``--out``, ``--resume``, ``--dataset`` or ``--predictions``.
        address: Ray cluster to join (``"auto"``, ``"ray://head:10001"``, ...); None starts a
            local one with ``workers`` CPUs. When Ray is initialized already, that connection
            is used and ``address``/``workers`` are ignored.
        workers: CPUs of the local cluster (tasks running at once, with ``cpus_per_task=1``);
            default: every core.
        max_retries: retries of a shard's task after a worker death or a failed run.
        bin: the certipose binary (default: $CERTIPOSE_BIN, else ``certipose`` on PATH); the same
            path must work on every node.
        cpus_per_task, gpus_per_task: the Ray resources of each task; the CPU backend runs
            ``ceil(cpus_per_task)`` threads (``RAYON_NUM_THREADS``) unless the workers set it.
        resume: continue an interrupted run into ``out``: every shard runs again with
            ``--resume`` (from its journal where it has one).
        quiet: no progress output (the shards run with ``--quiet``).

    Raises:
        RayCorrectError: bad inputs, a non-empty ``out``, a shard failed after its retries (the
            message holds the tail of its output), or the merge failed.
        ImportError: Ray is not installed.
    """
    begin = time.time()
    exe = find_binary(bin)
    dataset = Path(dataset).resolve()
    if isinstance(predictions, (str, os.PathLike)):
        predictions = [predictions]
    preds = [Path(p).resolve() for p in predictions]
    out = Path(out).resolve()
    options = [os.fspath(o) for o in options]
    _check_inputs(dataset, preds, out, shards, options, resume)
    if max_retries < 0:
        raise RayCorrectError(f"max_retries must be >= 0, got {max_retries}")
    ray = _import_ray()
    test_kill = os.environ.get(TEST_KILL_ENV)
    kill_shard = int(test_kill) if test_kill not in (None, "") else None

    def say(msg: str) -> None:
        if not quiet:
            print(f"certipose.ray: {msg}", file=sys.stderr, flush=True)

    started_here = False
    if not ray.is_initialized():
        level = logging.WARNING if quiet else logging.INFO
        if address is None:
            ray.init(num_cpus=workers or os.cpu_count(), include_dashboard=False, log_to_driver=not quiet,
                     logging_level=level)
        else:
            ray.init(address=address, log_to_driver=not quiet, logging_level=level)
        started_here = True
    try:
        if __name__ != "__main__":
            # The workers get the task function by value: they need no certipose package.
            ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
        task = ray.remote(max_retries=max_retries, retry_exceptions=True,
                          num_cpus=cpus_per_task, num_gpus=gpus_per_task)(_run_shard)
        shard_root = out / "shards"
        shard_root.mkdir(parents=True, exist_ok=True)
        base = [exe, "correct", "--dataset", str(dataset)]
        for p in preds:
            base += ["--predictions", str(p)]
        base += options + (["--quiet"] if quiet and "--quiet" not in options else [])
        cpus = ray.cluster_resources().get("CPU", 0)
        say(f"{shards} shard(s) of {dataset} on Ray ({cpus:g} CPUs, {cpus_per_task:g} per task), "
            f"up to {max_retries} retries each; out: {out}")
        threads = max(1, math.ceil(cpus_per_task))
        refs = {}
        for i in range(shards):
            d = shard_root / f"shard_{i}"
            cmd = base + ["--shard", f"{i}/{shards}", "--resume", "--out", str(d)]
            refs[task.remote(cmd, i, shards, str(d), threads, not quiet, kill_shard == i)] = i
        pending = list(refs)
        results: Dict[int, ShardResult] = {}
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    i = refs[ref]
                    try:
                        r = ray.get(ref)
                    except ray.exceptions.RayTaskError as e:
                        cause = getattr(e, "cause", None) or e
                        raise RayCorrectError(
                            f"shard {i}/{shards} failed after {max_retries} retries: {cause}") from None
                    except ray.exceptions.RayError as e:
                        log = shard_root / f"shard_{i}.log"
                        raise RayCorrectError(
                            f"shard {i}/{shards} failed after {max_retries} retries: {type(e).__name__}: "
                            f"{str(e).splitlines()[0] if str(e) else ''}; log: {log}\n"
                            f"--- last lines of its log ---\n{_log_tail(log)}") from None
                    res = ShardResult(index=i, dir=Path(r["dir"]), attempts=r["attempts"], seconds=r["seconds"],
                                      host=r["host"], images=r["images"], resumed_images=r["resumed_images"],
                                      summary=r["summary"])
                    results[i] = res
                    extra = f", resumed at {res.resumed_images} images" if res.resumed_images is not None else ""
                    say(f"shard {i}/{shards} done on {res.host}: {res.images} images in {res.seconds:.1f} s, "
                        f"attempt {res.attempts}{extra} ({len(results)}/{shards} shards, "
                        f"{time.time() - begin:.1f} s)")
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
    finally:
        if started_here:
            ray.shutdown()

    dirs = [str(results[i].dir) for i in range(shards)]
    merged = subprocess.run([exe, "merge", "--out", str(out), *dirs], capture_output=True, text=True)
    if merged.returncode != 0:
        raise RayCorrectError(f"certipose merge --out {out} failed (exit status {merged.returncode}):\n"
                              + (merged.stderr or merged.stdout).strip())
    outputs = [Path(line.strip()) for line in merged.stdout.splitlines() if line.startswith("  ")]
    shard_list = [results[i] for i in range(shards)]
    totals: Dict[str, int] = {}
    for key in ("images", "estimates", "skipped", "diverged", "certified", "ensemble", "ensemble_certified"):
        totals[key] = sum(int(s.summary.get(key, 0)) for s in shard_list)
    seconds = time.time() - begin
    report = {
        "shards": shards,
        "seconds": seconds,
        "totals": totals,
        "outputs": [str(p) for p in outputs],
        "per_shard": [{"index": s.index, "dir": str(s.dir), "attempts": s.attempts, "host": s.host,
                       "images": s.images, "seconds": s.seconds, "resumed_images": s.resumed_images}
                      for s in shard_list],
    }
    (out / "ray_summary.json").write_text(json.dumps(report, indent=2) + "\n")
    retried = sum(1 for s in shard_list if s.attempts > 1)
    say(f"merged {shards} shard(s) into {out} in {seconds:.1f} s: {totals['estimates']} estimates in "
        f"{totals['images']} images, {totals['certified']} certified; {retried} shard(s) retried")
    return RayRun(out=out, outputs=outputs, shards=shard_list, seconds=seconds)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m certipose.ray",
        description=__doc__.split("\n\n")[0],
        allow_abbrev=False,
    )
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser(
        "correct",
        allow_abbrev=False,
        help="certipose correct in N Ray tasks, merged",
        description="certipose correct in N Ray tasks (one per shard, retried, resumed from the "
                    "journal), merged into OUT. Options not listed here are passed to every "
                    "`certipose correct` as given (e.g. --keypoints, --method, --backend, --masks).",
    )
    c.add_argument("--dataset", required=True, type=Path, help="BOP dataset folder (on a filesystem every node sees)")
    c.add_argument("--predictions", required=True, action="append", type=Path,
                   help="an estimator's BOP results CSV; repeat for an ensemble (preference order)")
    c.add_argument("--out", required=True, type=Path, help="output folder (empty or absent): merged files, shards/")
    c.add_argument("--shards", required=True, type=int, help="number of shards, one Ray task each")
    c.add_argument("--address", default=None,
                   help="Ray cluster to join (auto, ray://HEAD:10001, ...); default: start a local one")
    c.add_argument("--workers", type=int, default=None,
                   help="CPUs of the local cluster (default: every core); ignored with --address")
    c.add_argument("--max-retries", type=int, default=3, help="retries of a failed shard task (default: 3)")
    c.add_argument("--bin", default=None, help="certipose binary (default: $CERTIPOSE_BIN, else certipose on PATH)")
    c.add_argument("--cpus-per-task", type=float, default=1.0, help="Ray CPUs of each shard task (default: 1)")
    c.add_argument("--gpus-per-task", type=float, default=0.0, help="Ray GPUs of each shard task (default: 0)")
    c.add_argument("--resume", action="store_true",
                   help="continue an interrupted certipose.ray run into OUT (every shard with --resume)")
    c.add_argument("--quiet", action="store_true", help="no progress output")
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """The command line; returns the exit status (0, or 2 with the error on stderr)."""
    args, rest = parser().parse_known_args(argv)
    try:
        correct(args.dataset, args.predictions, args.out, shards=args.shards, options=rest,
                address=args.address, workers=args.workers, max_retries=args.max_retries, bin=args.bin,
                cpus_per_task=args.cpus_per_task, gpus_per_task=args.gpus_per_task, resume=args.resume,
                quiet=args.quiet)
    except (RayCorrectError, ImportError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
