"""Batch jobs: outfits × characters (schemas/job.schema.json) as a stage graph.

    outfit node     load garments, garment_corr, garment_fit        once per outfit
    character node  load character, body_corr, character_fit, SDF   once per character
    pair node       cloth, metrics, outputs (+ pair record)         once per outfit × character,
                                                                    after both of its parents

Both engines run this one graph through the one stage cache: ``local`` in this process (or a
process pool with ``workers``), ``ray`` as Ray tasks (``sdk.batch_ray``), where the parents'
results reach the pair tasks through Ray's object store. A node never raises: a bad asset
becomes a :class:`Failed` value that fails only the pairs depending on it. A pair whose outputs
and pair record are complete and valid is skipped on a re-run (``resume``), so re-running a
finished job does no work. Every node runs single-threaded (BLAS, OpenMP, onnxruntime) on both
engines: one task is one core, and both engines give the same bits. The summary follows
schemas/job_result.schema.json.
"""
from __future__ import annotations

import copy
import hashlib
import json
import os
import shutil
import time
from dataclasses import asdict, dataclass

from . import __version__
from .errors import LuivitonError, OptionsError
from .io.paths import safe_label
from .schemas import validate

ENGINES = ("local", "ray")
MAX_RETRIES = 2          # re-runs of a task whose worker died (killed, out of memory) before its pairs fail
PAIR_RECORD = "pair.json"  # written last in a pair's folder: its presence and hashes mark the pair complete
STATE_DIR = ".batch"     # per-run bookkeeping under output_dir (attempt logs), removed when the run ends
# one thread per task, so a scheduler's CPU accounting (one task = one core) is honest
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "LUIVITON_ORT_THREADS": "1"}
STAGES = {"outfit": ("garment_corr", "garment_fit"),
          "character": ("body_corr", "character_fit", "character_sdf"),
          "pair": ("cloth",)}


# ----------------------------------------------------------------------------- the job

def load_job(path: str) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            job = json.load(f)
    except FileNotFoundError:
        raise OptionsError(f"{path}: job file not found") from None
    except json.JSONDecodeError as e:
        raise OptionsError(f"{path}: not valid JSON (line {e.lineno}: {e.msg})") from None
    except UnicodeDecodeError as e:
        raise OptionsError(f"{path}: a job file must be UTF-8 (invalid byte at offset {e.start})") from None
    except (OSError, RecursionError, ValueError) as e:
        raise OptionsError(f"{path}: job file unreadable ({type(e).__name__})") from None
    return _resolve_job(job, os.path.dirname(os.path.abspath(path)), f"job {path}")


def _resolve_job(job: dict, base: str, what: str) -> dict:
    """Validated copy of ``job`` with its paths made absolute (relative to ``base``)."""
    validate(job, "job.schema.json", what)
    job = json.loads(json.dumps(job))
    for c in job["characters"]:
        c["path"] = os.path.join(base, c["path"])
    for o in job["outfits"]:
        for g in o["garments"]:
            g["path"] = os.path.join(base, g["path"])
    job["output_dir"] = os.path.join(base, job["output_dir"])
    job["job_dir"] = base   # user pins name files relative to the job file
    if "cache_dir" in job:
        job["cache_dir"] = os.path.join(base, job["cache_dir"])
    return job


# labels become one safe path component: a name cannot write outside output_dir
def outfit_label(outfit: dict, i: int) -> str:
    return safe_label(outfit.get("name", ""), f"outfit{i}")


def character_label(cdesc: dict, i: int) -> str:
    return safe_label(cdesc.get("name", os.path.splitext(os.path.basename(cdesc["path"]))[0]), f"character{i}")


def dress_options(job: dict):
    """The job's :class:`sdk.pipeline.DressOptions` (validated; cache: the job's or the default)."""
    from .pipeline import DressOptions

    o = job.get("options", {})
    kw = {k: o[k] for k in ("size", "frames", "static_frames", "character_frames", "seed", "quality",
                            "correspondence", "facing") if k in o}
    if "cache_dir" in job:
        kw["cache_dir"] = job["cache_dir"]
    return DressOptions(quiet=True, **kw).validate()


@dataclass(frozen=True)
class Node:
    """One task of the graph. ``spec``: what it reads (JSON-able); ``deps``: parent node ids,
    whose values are passed after ``spec`` and the run context."""

    id: str
    kind: str
    spec: dict
    deps: tuple = ()


@dataclass
class Plan:
    """Nodes in dependency order (parents first) and the job's pairs (name, out_dir, key, ...)."""

    nodes: list
    pairs: list
    skipped: list


@dataclass(frozen=True)
class Context:
    """What every node needs besides its spec (picklable: it travels to the workers)."""

    options: object
    formats: tuple
    rigged: bool
    preview: bool
    state_dir: str
    garment_only: bool = False
    rest_obj: bool = False


def _file_sha(path: str) -> str:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    except OSError:
        return "unreadable"   # the node that loads it reports the typed error
    return h.hexdigest()


def pair_key(outfit: dict, cdesc: dict, ctx: Context, shas: dict, job_dir: str) -> str:
    """Hash of everything a pair's outputs depend on: input file contents, load and dress
    options, output options and the SDK version."""
    from .results import hash_arrays

    o = {k: v for k, v in asdict(ctx.options).items() if k not in ("quiet", "cache_dir")}
    pin_files = [_file_sha(os.path.join(job_dir, pd["file"])) for g in outfit["garments"]
                 for pd in g.get("pins", []) if "file" in pd]
    return hash_arrays([dict(g, path=shas[g["path"]]) for g in outfit["garments"]], pin_files,
                       dict(cdesc, path=shas[cdesc["path"]]), o,
                       {"formats": list(ctx.formats), "rigged": ctx.rigged, "preview": ctx.preview,
                        "garment_only": ctx.garment_only, "rest_obj": ctx.rest_obj}, __version__)


def plan_job(job: dict, ctx: Context, resume: bool = True) -> Plan:
    """The graph of ``job``: nodes only for the pairs still to do (all of them unless ``resume``)."""
    paths = {c["path"] for c in job["characters"]} | {g["path"] for o in job["outfits"] for g in o["garments"]}
    shas = {p: _file_sha(p) for p in sorted(paths)}
    pairs, todo, skipped = [], [], []
    for oi, outfit in enumerate(job["outfits"]):
        for ci, cdesc in enumerate(job["characters"]):
            oname, cname = outfit_label(outfit, oi), character_label(cdesc, ci)
            p = {"name": f"{oname}__{cname}", "outfit": oname, "character": cname, "oi": oi, "ci": ci,
                 "output_dir": os.path.join(job["output_dir"], f"{oname}__{cname}"),
                 "key": pair_key(outfit, cdesc, ctx, shas, job["job_dir"])}
            pairs.append(p)
            (skipped if resume and pair_complete(p["output_dir"], p["key"]) else todo).append(p)
    nodes = []
    for oi in sorted({p["oi"] for p in todo}):
        nodes.append(Node(f"outfit:{oi}", "outfit", {"outfit": job["outfits"][oi], "index": oi,
                                                    "job_dir": job["job_dir"]}))
    for ci in sorted({p["ci"] for p in todo}):
        nodes.append(Node(f"character:{ci}", "character", {"character": job["characters"][ci]}))
    for p in todo:
        nodes.append(Node(f"pair:{p['name']}", "pair", {"output_dir": p["output_dir"], "key": p["key"]},
                          (f"outfit:{p['oi']}", f"character:{p['ci']}")))
    return Plan(nodes=nodes, pairs=pairs, skipped=skipped)


def pair_complete(out_dir: str, key: str) -> bool:
    """True when ``out_dir`` holds a pair record for ``key`` whose every output file exists
    with the recorded hash and whose manifest is a valid, successful result."""
    try:
        with open(os.path.join(out_dir, PAIR_RECORD), encoding="utf-8") as f:
            rec = json.load(f)
        if rec.get("key") != key:
            return False
        for rel, sha in rec["files"].items():
            if _file_sha(os.path.join(out_dir, rel)) != sha:
                return False
        with open(os.path.join(out_dir, rec["manifest"]), encoding="utf-8") as f:
            man = json.load(f)
        validate(man, "result.schema.json", "pair manifest")
        return man.get("ok") is True
    except (OSError, ValueError, KeyError, TypeError, LuivitonError):
        return False


# ----------------------------------------------------------------------------- nodes

@dataclass
class Failed:
    """The value of a node that could not be computed: the typed error and where it arose."""

    error: str
    message: str
    node: str


@dataclass
class SideValue:
    """An outfit's garments or a character, with its stage results as the memory a pair's
    :func:`sdk.pipeline.run_stages` reuses ((stage, key) -> result) and its node's stage log."""

    assets: object
    memory: dict
    log: dict


class _Silent:
    """Progress sink of the workers (their stages are reported from the stage logs)."""

    quiet = True

    def stage(self, *a, **k):
        pass

    bar = frames = emit = stage

    def frame_callback(self, *a, **k):
        return self.stage


_BODY = []


def _body():
    """The proxy body model, loaded once per worker process."""
    if not _BODY:
        from .body import load_default_body

        _BODY.append(load_default_body())
    return _BODY[0]


def _log_dict(log) -> dict:
    return {"timings_s": dict(log.timings_s), "cache": dict(log.cache), "keys": dict(log.keys),
            "fallbacks": list(log.fallbacks), "warnings": list(log.warnings)}


def side_stages(scope: str, assets, opts) -> tuple[dict, dict]:
    """Run (or load) the stages of one scope of :mod:`sdk.graph`: "garment" on an outfit's
    garments, "character" on a character (with its collider grid when frames collide with it).
    Returns (memory {(stage, key): result}, stage log)."""
    from . import graph
    from .cache import StageCache, StageLog
    from .stages import Outfit

    log = StageLog()
    cache = StageCache(opts.cache_dir, log, _Silent())
    body = _body()

    inp = (graph.Inputs.make(Outfit.combine(assets), None, body, opts) if scope == "garment"
           else graph.Inputs.make(None, assets, body, opts))
    # a turned character's stages run on it turned to +z ("auto" facing), as the pair's will
    r, _ = graph.facing_runner(inp, cache, [s for s in graph.GRAPH if s.scope == scope])
    res = r.run()
    if scope == "character" and opts.character_frames > 0:
        res["character_sdf"] = r.get("character_sdf")
    facing = {k: v for k, v in cache.memory.items() if k[0] == "facing"}   # the pair reads it, not measures again
    return {**facing, **{(n, r.keys[n]): v for n, v in res.items()}}, _log_dict(log)


def _outfit(spec: dict, ctx: Context):
    from .io import load_garment
    from .pins import PinSpec

    gs, oi = [], spec["index"]
    for gi, gd in enumerate(spec["outfit"]["garments"]):
        g = load_garment(gd["path"], units=gd.get("units", "auto"), up=gd.get("up", "y"),
                         layer=gd.get("layer", gi), material=gd.get("material", "cotton"))
        g.materials = dict(gd.get("materials", {}))
        g.pins = [PinSpec.from_json(pd, spec["job_dir"], f"outfits[{oi}].garments[{gi}].pins[{k}]")
                  for k, pd in enumerate(gd.get("pins", []))]
        gs.append(g)
    mem, log = side_stages("garment", gs, ctx.options)
    return SideValue(gs, mem, log), log


def _character(spec: dict, ctx: Context):
    from .io import load_character

    c = spec["character"]
    ch = load_character(c["path"], units=c.get("units", "auto"), up=c.get("up", "auto"))
    mem, log = side_stages("character", ch, ctx.options)
    return SideValue(ch, mem, log), log


def _pair(spec: dict, ctx: Context, ov: SideValue, cv: SideValue):
    """Cloth, metrics and outputs of one pair; its parents' stages come from their memory."""
    from .outputs import write_outputs
    from .pipeline import run_stages

    # arrays from Ray's object store are read-only views; the solver and the writers expect their own
    ov, cv = copy.deepcopy(ov), copy.deepcopy(cv)
    res = run_stages(list(ov.assets), cv.assets, ctx.options, body=_body(), memory={**ov.memory, **cv.memory})
    own = _log_dict(res.log)   # the parents' stages appear here as memory hits
    res.log = merged_log(own, ov.log, cv.log)   # the manifest shows what each stage really did
    out_dir = spec["output_dir"]
    outputs = write_outputs(res, out_dir, formats=ctx.formats, rigged=ctx.rigged, preview=ctx.preview,
                            garment_only=ctx.garment_only, rest_obj=ctx.rest_obj)
    write_pair_record(out_dir, spec["key"], outputs)
    with open(outputs["manifest"], encoding="utf-8") as f:
        return json.load(f), own


def merged_log(*logs: dict):
    """One StageLog from several nodes' logs, later ones winning (``total``: the sum of the
    stage times)."""
    from .cache import StageLog

    out = StageLog()
    for lg in logs:
        out.timings_s.update({k: v for k, v in lg["timings_s"].items() if k != "total"})
        out.cache.update(lg["cache"])
        out.keys.update(lg["keys"])
        out.fallbacks += [f for f in lg["fallbacks"] if f not in out.fallbacks]
        out.warnings += [w for w in lg["warnings"] if w not in out.warnings]
    out.timings_s["total"] = sum(out.timings_s.values())
    return out


def write_pair_record(out_dir: str, key: str, outputs: dict) -> None:
    from .io.atomic import write_text_atomic

    files = {os.path.relpath(p, out_dir): _file_sha(p) for k, p in outputs.items() if k != "manifest"}
    rec = {"key": key, "sdk_version": __version__, "manifest": os.path.relpath(outputs["manifest"], out_dir),
           "files": files}
    write_text_atomic(os.path.join(out_dir, PAIR_RECORD), json.dumps(rec, indent=1, sort_keys=True))


NODE_FUNCTIONS = {"outfit": _outfit, "character": _character, "pair": _pair}


def stage_events(kind: str, log: dict) -> list:
    """The node's stage events (``--progress json`` form) from its log; a pair reports only its
    own stages (its parents' appear in its log as memory hits)."""
    out = []
    for name, c in log["cache"].items():
        if kind == "pair" and name not in STAGES["pair"] and c == "hit":
            continue
        ev = {"v": 1, "event": "stage", "stage": name, "status": "done" if c in ("miss", "computed") else "cached"}
        if name in log["timings_s"]:
            ev["seconds"] = round(log["timings_s"][name], 3)
        out.append(ev)
    return out


def _record_attempt(ctx: Context, node: Node) -> None:
    """Append this attempt (pid) to the node's attempt log: retries = lines - 1, on any engine."""
    d = os.path.join(ctx.state_dir, "attempts")
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, node.id.replace(":", "-").replace(os.sep, "_")), "a", encoding="utf-8") as f:
        f.write(f"{os.getpid()}\n")


def execute(node: Node, ctx: Context, *parents):
    """Run one node single-threaded (see THREAD_ENV); returns (value, meta). Never raises for bad
    input or SDK bugs: the value is then a :class:`Failed`. ``meta``: the node's stage log,
    events, seconds, pid (small)."""
    from threadpoolctl import threadpool_limits

    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)
    try:
        with threadpool_limits(limits=1):   # BLAS / OpenMP already loaded in this process
            return _execute(node, ctx, *parents)
    finally:
        _restore_env(saved)


def _restore_env(saved: dict) -> None:
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def _execute(node: Node, ctx: Context, *parents):
    _record_attempt(ctx, node)
    t0 = time.perf_counter()
    log = {"timings_s": {}, "cache": {}, "keys": {}, "fallbacks": [], "warnings": []}
    value = next((p for p in parents if isinstance(p, Failed)), None)
    if value is None:
        try:
            value, log = NODE_FUNCTIONS[node.kind](node.spec, ctx, *parents)
        except LuivitonError as e:
            value = Failed(type(e).__name__, str(e), node.id)
        except Exception as e:  # an SDK bug fails this node's pairs, not the job
            import traceback

            where = traceback.extract_tb(e.__traceback__)[-1]
            value = Failed("InternalError", f"{type(e).__name__}: {e} (at {os.path.basename(where.filename)}:"
                           f"{where.lineno}; please report it)", node.id)
    meta = {"node": node.id, "kind": node.kind, "seconds": time.perf_counter() - t0, "pid": os.getpid(),
            "log": log, "events": stage_events(node.kind, log),
            "error": asdict(value) if isinstance(value, Failed) else None}
    if node.kind == "pair" and not isinstance(value, Failed):
        meta["manifest"] = value
    return value, meta


# ----------------------------------------------------------------------------- engines

def _topological(nodes: list, run) -> dict:
    """Run nodes in order with ``run(node, *parent_values) -> (value, meta)``; returns metas."""
    values, metas = {}, {}
    for n in nodes:
        values[n.id], metas[n.id] = run(n, *(values[d] for d in n.deps))
        if n.kind == "pair":
            values.pop(n.id)   # outputs are on disk; keep memory flat over a long job
    return metas


def run_local(nodes: list, ctx: Context, workers: int = 1, on_meta=None) -> dict:
    """The in-process engine (``workers`` > 1: a process pool, one thread per process)."""
    on_meta = on_meta or (lambda m: None)
    if workers <= 1:
        def run(n, *parents):
            v, m = execute(n, ctx, *parents)
            on_meta(m)
            return v, m
        return _topological(nodes, run)
    return _run_pool(nodes, ctx, workers, on_meta)


def _run_pool(nodes: list, ctx: Context, workers: int, on_meta) -> dict:
    import concurrent.futures as cf
    import multiprocessing as mp

    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)   # spawned children start with one BLAS / ORT thread
    try:
        with cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            values, metas, futs = {}, {}, {}
            pending = list(nodes)
            while pending or futs:
                for n in [n for n in pending if all(d in values for d in n.deps)]:
                    pending.remove(n)
                    futs[pool.submit(execute, n, ctx, *(values[d] for d in n.deps))] = n
                done, _ = cf.wait(futs, return_when=cf.FIRST_COMPLETED)
                for f in done:
                    n = futs.pop(f)
                    try:
                        values[n.id], metas[n.id] = f.result()
                    except Exception as e:   # the worker process died (killed, out of memory)
                        values[n.id] = Failed(type(e).__name__, str(e), n.id)
                        metas[n.id] = crashed_meta(n, values[n.id])
                    on_meta(metas[n.id])
            return metas
    finally:
        _restore_env(saved)


def crashed_meta(node: Node, failed: Failed) -> dict:
    """Meta of a node whose worker never returned (after the engine's retries)."""
    return {"node": node.id, "kind": node.kind, "seconds": 0.0, "pid": None,
            "log": {"timings_s": {}, "cache": {}, "keys": {}, "fallbacks": [], "warnings": []},
            "events": [], "error": asdict(failed)}


# ----------------------------------------------------------------------------- the job run

def run_job(job, engine: str = "local", address: str | None = None, workers: int | None = None,
            resume: bool = True, progress=None, max_retries: int = MAX_RETRIES) -> dict:
    """Run every (outfit, character) pair of ``job`` (a job file path or a job dict, whose
    relative paths are then relative to the working directory); a failing pair is reported,
    never fatal. Returns the job summary (schemas/job_result.schema.json), also written to
    ``<output_dir>/job.result.json`` with a contact sheet of every dressed pair.

    engine: "local" (this process; ``workers`` > 1: a process pool) or "ray" (``address``: an
    existing cluster, else a local Ray instance with ``workers`` CPUs, default all cores).
    resume: skip pairs whose outputs are complete and valid for the same inputs and options.
    progress: a callback receiving the JSON events (per pair: ``pair``; per stage: ``stage``).
    """
    if engine not in ENGINES:
        raise OptionsError(f"engine: must be one of {', '.join(ENGINES)}, got {engine!r}")
    if address is not None and engine != "ray":
        raise OptionsError("address: joining a cluster needs engine='ray' (--engine ray)")
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise OptionsError(f"workers: must be a positive integer, got {workers!r}")
    job = load_job(job) if isinstance(job, (str, os.PathLike)) else _resolve_job(job, os.getcwd(), "job")
    o = job.get("options", {})
    state_dir = os.path.join(job["output_dir"], STATE_DIR)
    ctx = Context(options=dress_options(job), formats=tuple(o.get("formats", ("obj", "glb"))),
                  rigged=o.get("rigged", True), preview=o.get("preview", True), state_dir=state_dir,
                  garment_only=o.get("garment_only", False), rest_obj=o.get("rest_obj", False))
    t0 = time.perf_counter()
    plan = plan_job(job, ctx, resume)
    emit = _emitter(progress, t0)
    emit("batch", status="start", engine=engine, pairs=len(plan.pairs), to_run=len(plan.pairs) - len(plan.skipped))
    for p in plan.skipped:
        emit("pair", pair=p["name"], status="skipped")
    shutil.rmtree(state_dir, ignore_errors=True)
    pair_names = {f"pair:{p['name']}": p["name"] for p in plan.pairs}
    on_meta = _meta_reporter(emit, pair_names)
    if not plan.nodes:
        metas = {}
    elif engine == "ray":
        from .batch_ray import run_ray

        metas = run_ray(plan.nodes, ctx, address=address, workers=workers, max_retries=max_retries,
                        on_meta=on_meta)
    else:
        metas = run_local(plan.nodes, ctx, workers or 1, on_meta=on_meta)
    attempts = _attempts(state_dir)
    shutil.rmtree(state_dir, ignore_errors=True)
    summary = job_summary(job, plan, metas, attempts, engine, workers, address, time.perf_counter() - t0)
    sheet = os.path.join(job["output_dir"], "contact_sheet.png")
    if contact_sheet(summary, sheet, len(job["outfits"]), len(job["characters"])):
        summary["contact_sheet"] = sheet
    validate(summary, "job_result.schema.json", "job summary")
    from .io.atomic import write_text_atomic

    write_text_atomic(os.path.join(job["output_dir"], "job.result.json"), json.dumps(summary, indent=1))
    emit("batch", status="done", ok=summary["ok"], done=summary["counts"]["done"],
         failed=summary["counts"]["failed"], skipped=summary["counts"]["skipped"])
    return summary


def _emitter(progress, t0: float):
    def emit(event: str, **fields):
        if progress is not None:
            progress({"v": 1, "event": event, "t": round(time.perf_counter() - t0, 3), **fields})
    return emit


def _meta_reporter(emit, pair_names: dict):
    """Turns each finished node's meta into events: its stage events (tagged with the pair or
    the shared node), then a ``pair`` event for pair nodes."""
    def on_meta(m: dict) -> None:
        tag = {"job": pair_names[m["node"]]} if m["kind"] == "pair" else {"node": m["node"]}
        for ev in m["events"]:
            emit(ev["event"], **{k: v for k, v in ev.items() if k not in ("v", "event", "t")}, **tag)
        if m["kind"] == "pair":
            st = {"status": "failed", "error": m["error"]["error"]} if m["error"] else {"status": "done"}
            emit("pair", pair=pair_names[m["node"]], seconds=round(m["seconds"], 3), **st)
    return on_meta


def _attempts(state_dir: str) -> dict:
    d = os.path.join(state_dir, "attempts")
    out = {}
    for name in os.listdir(d) if os.path.isdir(d) else ():
        with open(os.path.join(d, name), encoding="utf-8") as f:
            out[name] = sum(1 for line in f if line.strip())
    return out


def _retries(attempts: dict, node_id: str) -> int:
    return max(attempts.get(node_id.replace(":", "-").replace(os.sep, "_"), 1) - 1, 0)


def _stage_runs(log: dict) -> list:
    return sorted(s for s, c in log["cache"].items() if c in ("miss", "computed"))


def job_summary(job: dict, plan: Plan, metas: dict, attempts: dict, engine: str, workers, address,
                wall_s: float) -> dict:
    nodes = []
    for n in plan.nodes:
        m = metas[n.id]
        nodes.append({"id": n.id, "kind": n.kind, "status": "failed" if m["error"] else "done",
                      "seconds": round(m["seconds"], 3), "attempts": _retries(attempts, n.id) + 1,
                      "stages_run": _stage_runs(m["log"]), "cache": m["log"]["cache"],
                      **({"error": m["error"]["error"], "message": m["error"]["message"]} if m["error"] else {})})
    by_id = {n["id"]: n for n in nodes}
    pairs = [_pair_entry(p, metas, by_id, plan.skipped) for p in plan.pairs]
    runs = {s: 0 for k in STAGES.values() for s in k}
    for n in nodes:
        for s in n["stages_run"]:
            runs[s] = runs.get(s, 0) + 1
    # pair by pair (no sharing), every pair would have run its parents' stages itself
    alone = {s: 0 for s in runs}
    for n in plan.nodes:
        if n.kind == "pair":
            for nid in (*n.deps, n.id):
                for s in by_id[nid]["stages_run"]:
                    alone[s] = alone.get(s, 0) + 1
    ran, would = sum(runs.values()), sum(alone.values())
    counts = {s: sum(1 for p in pairs if p["status"] == s) for s in ("done", "skipped", "failed")}
    return {"ok": counts["failed"] == 0, "sdk_version": __version__, "engine": engine,
            "workers": workers, "address": address, "output_dir": job["output_dir"],
            "wall_s": round(wall_s, 3), "counts": dict(counts, pairs=len(pairs)),
            "pairs_per_minute": round(60.0 * counts["done"] / wall_s, 3) if wall_s > 0 else 0.0,
            "stage_runs": runs, "stage_runs_pair_by_pair": alone,
            "reuse_factor": round(would / ran, 3) if ran else None,
            "pairs": pairs, "nodes": nodes}


def _pair_entry(p: dict, metas: dict, nodes: dict, skipped: list) -> dict:
    """One pair's line of the summary: status, outputs, timings, metrics, cache, retries."""
    e = {"name": p["name"], "outfit": p["outfit"], "character": p["character"], "output_dir": p["output_dir"]}
    if any(s is p for s in skipped):
        man = _read_manifest(p["output_dir"])
        return dict(e, status="skipped", outputs=man.get("outputs", {}), metrics=man.get("metrics", {}),
                    timings_s={}, cache={}, retries={"outfit": 0, "character": 0, "pair": 0})
    nid = f"pair:{p['name']}"
    m = metas[nid]
    retries = {"outfit": nodes[f"outfit:{p['oi']}"]["attempts"] - 1,
               "character": nodes[f"character:{p['ci']}"]["attempts"] - 1, "pair": nodes[nid]["attempts"] - 1}
    if m["error"]:
        return dict(e, status="failed", error=m["error"]["error"], message=m["error"]["message"],
                    failed_node=m["error"]["node"], retries=retries, timings_s={}, cache={})
    man = m["manifest"]
    return dict(e, status="done", seconds=round(m["seconds"], 3), outputs=man["outputs"], metrics=man["metrics"],
                timings_s=man["timings_s"], cache=man["cache"], fallbacks=man["fallbacks"], retries=retries)


def _read_manifest(out_dir: str) -> dict:
    with open(os.path.join(out_dir, PAIR_RECORD), encoding="utf-8") as f:
        rec = json.load(f)
    with open(os.path.join(out_dir, rec["manifest"]), encoding="utf-8") as f:
        return json.load(f)


# ----------------------------------------------------------------------------- contact sheet

TILE = 240  # px per pair in the contact sheet


def contact_sheet(summary: dict, path: str, n_outfits: int, n_characters: int) -> bool:
    """One PNG of every pair's preview (rows: outfits, columns: characters); failed pairs show
    their error. False when no pair has a preview."""
    from PIL import Image, ImageDraw

    pairs = summary["pairs"]
    if not any("preview" in p.get("outputs", {}) for p in pairs):
        return False
    head = 18
    sheet = Image.new("RGB", (n_characters * TILE, n_outfits * (TILE + head)), "white")
    draw = ImageDraw.Draw(sheet)
    for i, p in enumerate(pairs):
        r, c = divmod(i, n_characters)
        x, y = c * TILE, r * (TILE + head)
        draw.text((x + 4, y + 3), p["name"][:38], fill="black")
        prev = p.get("outputs", {}).get("preview")
        if p["status"] != "failed" and prev and os.path.exists(prev):
            with Image.open(prev) as im:
                # the preview's lower row is the dressed character (sdk.outputs.render_preview): its first view
                w, h = im.size
                im = im.convert("RGB").crop((0, h // 2, min(w, h // 2), h))
                im.thumbnail((TILE, TILE))
                sheet.paste(im, (x + (TILE - im.width) // 2, y + head + (TILE - im.height) // 2))
        else:
            draw.rectangle((x + 2, y + head, x + TILE - 3, y + head + TILE - 3), fill=(235, 225, 225))
            draw.text((x + 8, y + head + TILE // 2 - 12), "failed: " + p.get("error", "?"), fill=(150, 0, 0))
    from .io.atomic import write_bytes_atomic
    import io as _io

    buf = _io.BytesIO()
    sheet.save(buf, format="PNG")
    write_bytes_atomic(path, buf.getvalue())
    return True
