"""The dressing pipeline: :func:`dress` and :func:`resize` run the stage graph of
:mod:`sdk.graph` (docs/architecture.md), each stage cached on disk under a key derived from
everything it reads, so a garment's correspondence and fit are reused for every character (and
a character's for every garment), and ``resize`` or a material change re-runs only the cloth
stage. Several garments are dressed together in one simulation, in layer order (inner first),
around one proxy fitted inside all of them.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

from . import __version__
from .cache import StageCache, StageLog, default_cache_dir
from .defaults import TRANSITION_FRAMES
from .errors import OptionsError
from .io import Character, Garment


def frame_limits(name: str) -> tuple[int, int]:
    """[min, max] of ``frames`` / ``static_frames``: the job schema's, so the API, the CLI and
    job files accept the same values."""
    from .schemas import load_schema

    p = load_schema("job.schema.json")["$defs"]["options"]["properties"][name]
    return int(p["minimum"]), int(p["maximum"])


FACINGS = ("auto", "check", "as_given")


@dataclass
class DressOptions:
    """Options of :func:`dress` (all JSON-able).

    size: None (1), a factor, [sx, sy, sz], or "auto" (from the fitted xyz scale s).
    material: preset name for every garment that names none (schemas/materials.json).
    frames / static_frames: transition frames proxy → proxy+D, then settling frames.
    character_frames: how many of the last frames collide with the real character mesh.
    cache_dir: stage cache folder (None disables caching). quiet: no progress output.
    correspondence: "auto" (the networks; a missing model file falls back to nearest-point
    projection, named in the result's fallbacks) or "nearest" (force that baseline).
    quality: cloth solver effort, "draft" (about half the work), "standard", "high".
    facing: "auto" (a character measured as turned away from +z by a multiple of 90 degrees is
    dressed turned to face +z and the drape turned back; the result's warnings say so), "check"
    (such a character is refused with CharacterFacingError) or "as_given" (the caller vouches
    that it faces +z: no measurement; for the rare character the measurement gets wrong).
    """

    size: object = None
    material: str | None = None
    frames: int = TRANSITION_FRAMES
    static_frames: int = 10
    character_frames: int = 6
    cache_dir: str | None = field(default_factory=default_cache_dir)
    quiet: bool = False
    seed: int = 0
    quality: str = "standard"
    correspondence: str = "auto"
    facing: str = "auto"

    def validate(self) -> "DressOptions":
        for name in ("frames", "static_frames"):
            lo, hi = frame_limits(name)
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
                raise OptionsError(f"options.{name}: must be an integer in [{lo}, {hi}], got {v!r}")
        if not isinstance(self.character_frames, int) or not 0 <= self.character_frames <= self.frames + self.static_frames:
            raise OptionsError("options.character_frames: must be an integer in [0, frames + static_frames]")
        if self.correspondence not in ("auto", "nearest"):
            raise OptionsError(f"options.correspondence: must be 'auto' or 'nearest', got {self.correspondence!r}")
        if self.facing not in FACINGS:
            raise OptionsError(f"options.facing: must be one of {', '.join(FACINGS)}, got {self.facing!r}")
        if self.quality not in ("draft", "standard", "high"):
            raise OptionsError(f"options.quality: must be draft, standard or high, got {self.quality!r}")
        if isinstance(self.material, str):
            from .schemas import load_schema

            known = load_schema("materials.json")["materials"]   # the names only: no solver import
            if self.material not in known:
                raise OptionsError(f"options.material: unknown material '{self.material}'; known presets: "
                                   f"{', '.join(sorted(known))}")
        elif self.material is not None:
            from .solve.cloth.materials import resolve_material

            resolve_material(self.material, "options.material")
        s = self.size
        if s is not None and not (isinstance(s, str) and s == "auto"):
            a = np.asarray(s, dtype=float) if not isinstance(s, str) else None
            if a is None or a.shape not in ((), (3,)) or not np.isfinite(a).all() or (a <= 0.3).any() or (a > 3).any():
                raise OptionsError(f"options.size: must be 'auto', a factor in (0.3, 3] or three of them, got {s!r}")
        return self


@dataclass
class DressResult:
    """What :func:`dress` returns.

    garments: the input garments (their meshes keep topology, order, UVs and groups);
    vertices: dressed positions per garment (N_i,3), internal frame (metres, y-up), on
    ``character`` as given;
    character: the input character; log: per-stage timings, cache hits, keys, fallbacks;
    metrics: interpenetration ratio against the character, strain, etc.;
    garment_corr, garment_fit, body_corr, character_fit, cloth: the stage results;
    cloth_key: the cloth result's cache key; body: the proxy body; options: the options used.
    facing_yaw_deg: the character's turn about the vertical axis that ``options.facing="auto"``
    corrected (degrees, +z towards +x; 0 when it faces +z): the stages (body_corr,
    character_fit, cloth) ran on the character turned by -facing_yaw_deg, so their results are
    in that frame; ``vertices`` are turned back.
    """

    garments: list
    vertices: list
    character: Character
    log: StageLog
    metrics: dict
    garment_corr: object
    garment_fit: object
    body_corr: object
    character_fit: object
    cloth: object
    cloth_key: str
    body: object
    options: DressOptions
    facing_yaw_deg: float = 0.0
    # stage results of this process ((stage, key) -> result): a resize reuses them without a disk cache
    memory: dict = field(default_factory=dict, repr=False)

    def meshes(self):
        """The dressed garments as :class:`sdk.mesh.Mesh` (input meshes with new positions)."""
        return [g.mesh.with_vertices(v) for g, v in zip(self.garments, self.vertices)]

    def manifest(self, outputs: dict | None = None, fallbacks=()) -> dict:
        """The result manifest (schemas/result.schema.json); ``fallbacks``: extra ones of the
        outputs (e.g. the rig's), added without changing the result."""
        return {"ok": True, "sdk_version": __version__,
                "character": self.character.mesh.source or self.character.mesh.name,
                "garments": [g.mesh.source or g.mesh.name for g in self.garments],
                "outputs": outputs or {}, "timings_s": {k: round(v, 3) for k, v in self.log.timings_s.items()},
                "cache": dict(self.log.cache), "metrics": self.metrics,
                "fallbacks": list(self.log.fallbacks) + list(fallbacks), "warnings": list(self.log.warnings),
                "character_facing_yaw_deg": self.facing_yaw_deg}


def run_stages(garments: list, character: Character, options: DressOptions, body=None,
               memory: dict | None = None, resize_from=None, progress=None) -> DressResult:
    """Run (or load from the cache) the stage graph on one outfit and one character.

    memory: stage results of an earlier run in this process ((stage, key) -> result), so a
    resize reuses them even without a disk cache.
    resize_from: (cloth key, ClothResult) of an earlier drape of the same pair: the graph then
    ends in ``cloth_resize`` (re-settle that drape at the new size) instead of ``cloth``.
    progress: a callback taking event dicts, or a :class:`sdk.progress.Progress` (see there).
    """
    from . import graph
    from .geometry import turned_y
    from .progress import as_progress
    from .results import hash_arrays
    from .stages import (FIT_TOUCH, METRICS_VERSION, CharacterColliders, DrapeMetrics, Outfit, dressing_metrics,
                         fit_metrics, outfit_user_pins, drape_warnings)

    opts = options.validate()
    if opts.correspondence == "auto":
        from .models import check_models

        check_models()   # a corrupted or mismatching model file fails here, before any stage
    log = StageLog()
    cache = StageCache(opts.cache_dir, log, as_progress(progress, opts.quiet), memory)
    if body is None:
        from .body import load_default_body

        body = load_default_body()
    t_all = time.perf_counter()
    outfit = Outfit.combine(garments)
    outfit_user_pins(outfit)  # resolved before any stage runs, so a bad pin fails fast
    runner, yaw = graph.facing_runner(graph.Inputs.make(outfit, character, body, opts, resize_from), cache)
    seen = runner.inp.character   # the character the stages see (turned to +z when yaw != 0)
    res = runner.run()
    last = "cloth_resize" if resize_from is not None else "cloth"
    gcorr, bcorr, cloth = res["garment_corr"], res["body_corr"], res[last]
    for what, corr in (("garment", gcorr), ("body", bcorr)):
        if corr.method != "network" and opts.correspondence == "auto":
            log.fallbacks.append(f"{what} correspondence: {corr.method}")
    log.warnings.extend(res["garment_fit"].warnings())   # an implausible inside fit is never silent
    if yaw:
        log.warnings.append(f"character measured as turned {yaw:.0f} degrees about the vertical axis from +z: "
                            f"dressed turned to face +z and the drape turned back (if it does face +z, the "
                            f"measurement is wrong: pass --facing as-given, DressOptions.facing='as_given')")
    if (bcorr.facing_residuals or {}).get("undetermined"):
        log.warnings.append("character facing could not be measured (the body network does not recognise it "
                            "well enough); taken as given (+z): check that the garment is not on backwards")
    if "seam_repair" in cloth.info:
        r = cloth.info["seam_repair"]
        log.warnings.append(f"box-mesh garment: {r['sliver_edges']} seam-bridge edges given cloth rest lengths; "
                            f"sewn on the fitted proxy for {r['sew_frames']} frames before the transition"
                            + (" (arms raised: the garment covers no arm)" if r.get("arms_raised") else ""))
    log.timings_s["total"] = time.perf_counter() - t_all
    verts = outfit.split(cloth.vertices)
    # the character's inside tester is shared by the metrics of every garment dressed on it
    colliders = cache.memory.setdefault(("colliders", runner.keys["character_sdf"]), CharacterColliders(seen))
    if "character_sdf" in res:   # this run's clean-up indices of the character, for its tester
        colliders.offer(res["character_sdf"].index_memo())
    # the metrics (seconds of inside tests on a 6k-vertex garment) are a pure function of the
    # drape, the fits and the character: cached under a key derived from those stages' keys
    mkey = hash_arrays("metrics", METRICS_VERSION, __version__,
                       [runner.keys[k] for k in (last, "garment_corr", "garment_fit", "character_fit")])
    metrics = dict(cache.derived("metrics", mkey, DrapeMetrics, lambda: DrapeMetrics(dressing_metrics(
        verts, outfit.garments, seen, colliders, res["garment_fit"], res["character_fit"], body, gcorr,
        rest_scale=cloth.info.get("resize", (1.0, 1.0, 1.0))))).values)
    log.warnings.extend(drape_warnings(metrics, [g.mesh.name for g in outfit.garments]))
    metrics["character_fit_chamfer"] = res["character_fit"].stats.get("chamfer_height_norm")
    metrics["proxy_outside_garment"] = res["garment_fit"].stats.get("proxy_outside")
    # a pure function of the garment fit: cached under its key (a resize reads it back)
    fkey = hash_arrays("fit_metrics", METRICS_VERSION, FIT_TOUCH, __version__, runner.keys["garment_fit"])
    metrics.update(cache.derived("fit_metrics", fkey, DrapeMetrics, lambda: DrapeMetrics(fit_metrics(
        outfit, res["garment_fit"], body))).values)
    if yaw:
        verts = [turned_y(v, yaw) for v in verts]
    return DressResult(garments=list(garments), vertices=verts, character=character, log=log, metrics=metrics,
                       garment_corr=gcorr, garment_fit=res["garment_fit"], body_corr=bcorr,
                       character_fit=res["character_fit"], cloth=cloth, cloth_key=runner.keys[last], body=body,
                       options=opts, facing_yaw_deg=yaw, memory=cache.memory)


def _as_garments(garments) -> list:
    from .io import load_garment

    if isinstance(garments, (Garment, str, os.PathLike)):
        garments = [garments]
    out = []
    for i, g in enumerate(garments):
        g = load_garment(g) if isinstance(g, (str, os.PathLike)) else g
        if not isinstance(g, Garment):
            raise OptionsError(f"garments[{i}]: expected a path or an sdk.io.Garment, got {type(g).__name__}")
        out.append(g)
    return out


def dress(garments, character, options: DressOptions | None = None, body=None, progress=None) -> DressResult:
    """Dress one garment or a layered outfit (list, inner first) onto a posed character.

    garments: path(s) or :class:`sdk.io.Garment`; character: path or :class:`sdk.io.Character`.
    progress: None (lines on stderr unless ``options.quiet``) or a callback that receives one
    event dict per stage change and cloth frame (``schemas/progress_event.schema.json``).
    The result keeps each garment's vertex count, order, faces and UVs; only positions change.
    """
    from .io import load_character

    gs = _as_garments(garments)
    ch = load_character(character) if isinstance(character, (str, os.PathLike)) else character
    if not isinstance(ch, Character):
        raise OptionsError(f"character: expected a path or an sdk.io.Character, got {type(ch).__name__}")
    return run_stages(gs, ch, options or DressOptions(), body=body, progress=progress)


def resize(result: DressResult, size, options: DressOptions | None = None, full: bool = False,
           progress=None) -> DressResult:
    """Re-dress ``result`` with a new garment size: only the cloth stage runs again.

    size: a factor (1.05 = 5 % larger rest shape), [sx, sy, sz], or "auto" (from the fitted s).
    By default the previous drape is re-settled at the new size on the character (seconds);
    ``full=True`` re-runs the whole transition with the new rest shape instead.
    progress: as for :func:`dress`.
    """
    from dataclasses import replace

    opts = replace(options or result.options, size=size)
    warm = None if full else (result.cloth_key, result.cloth)
    return run_stages(result.garments, result.character, opts, body=result.body, memory=result.memory,
                      resize_from=warm, progress=progress)
