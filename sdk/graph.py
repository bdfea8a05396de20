"""The dressing pipeline as a declared graph of stages, with cache keys derived, never written.

    outfit ────► garment_corr ──► garment_fit ───────────────┐
                      │                                       ├──► cloth ──► (cloth_resize)
    character ─► body_corr ─────► character_fit ─────────────┤
          └────► character_sdf (lazy: only when frames collide with the character; coarser
                   for a closed, consistently wound character) ─┘

A :class:`Stage` is a value: its name, version, scope ("garment" stages run once per outfit,
"character" stages once per character, "pair" stages once per outfit × character), the stages
it consumes, how its options dataclass is made from :class:`sdk.DressOptions` (validated, all
defaults included), the files and constants it reads, and a pure ``run(inputs, deps, options)``.

Its cache key (:func:`stage_key`) hashes everything that can change its result: the stage's
name and version and the SDK version; the content of the meshes it reads (and the proxy body's,
for stages that read the body); the keys of the stages it consumes; its options with their
defaults; the content ids of the files it reads (ONNX models, schemas/materials.json); its
constants (e.g. SEW_FRAMES, the quality presets). Keys need no stage to run, so a runner (this
module's :class:`Runner`, or a distributed one) can plan the whole graph first:

    inp = graph.Inputs.make(outfit, character, body, options)
    keys = graph.keys(inp)                        # {stage name: key}
    res = graph.run_stage(graph.STAGES["garment_corr"], inp, {})
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable, Mapping

from . import __version__
from . import stages as st
from .results import content_id, file_id, hash_arrays

SCOPES = ("garment", "character", "pair")


@dataclass(frozen=True)
class Inputs:
    """What the stages read besides each other's results.

    outfit: :class:`sdk.stages.Outfit` (None for a character-only run); character:
    :class:`sdk.io.Character` (None for a garment-only run); body: the proxy body model and
    body_id its content id; options: the :class:`sdk.DressOptions`; resize_from: (cloth key,
    ClothResult) of an earlier drape that ``cloth_resize`` re-settles.
    """

    outfit: object
    character: object
    body: object
    body_id: str
    options: object
    resize_from: tuple | None = None

    @classmethod
    def make(cls, outfit, character, body, options, resize_from=None, body_id: str | None = None) -> "Inputs":
        """``body_id``: the body's content id when the caller already has it (80 ms to compute)."""
        return cls(outfit, character, body, body_id or content_id(body), options, resize_from)


@dataclass(frozen=True)
class Stage:
    """One stage of the graph (see the module docstring). ``run(inputs, deps, options)``:
    ``deps`` maps each consumed stage's name to its result (resolved on access, so a lazy stage
    runs only when read). ``lazy``: run only when a consumer reads it."""

    name: str
    version: int
    scope: str
    consumes: tuple
    result: type
    run: Callable
    options: Callable
    reads: Callable                       # Inputs -> list of arrays / JSON-able items
    reads_body: bool = True
    files: Callable = lambda opts: ()     # options -> paths of the files it reads
    constants: Callable = lambda: {}
    lazy: bool = False

    def make_options(self, inp: Inputs):
        """The stage's options dataclass for ``inp`` (validated)."""
        return self.options(inp).validate()


def stage_key(stage: Stage, inp: Inputs, upstream: Mapping[str, str]) -> str:
    """The cache key of ``stage`` on ``inp``; ``upstream``: the keys of the stages it consumes."""
    opts = stage.make_options(inp)
    return hash_arrays("stage", stage.name, stage.version, __version__,
                       inp.body_id if stage.reads_body else None,
                       *stage.reads(inp),
                       [upstream[d] for d in stage.consumes],
                       dataclasses.asdict(opts),
                       [file_id(p) for p in stage.files(opts)],
                       stage.constants())


def keys(inp: Inputs, stages=None) -> dict:
    """{stage name: key} for every stage of ``stages`` (default: the dressing plan of ``inp``),
    in graph order; no stage runs."""
    out = {}
    for s in stages or plan(inp):
        out[s.name] = stage_key(s, inp, out)
    return out


def run_stage(stage: Stage, inp: Inputs, deps: Mapping):
    """Run one stage (no cache): ``deps`` maps the consumed stages' names to their results."""
    return stage.run(inp, deps, stage.make_options(inp))


# ----------------------------------------------------------------------------- the stages

def _dress(inp):
    return inp.options


def _garment_mesh(inp):
    return [inp.outfit.vertices, inp.outfit.faces]


def _character_mesh(inp):
    return [inp.character.vertices, inp.character.faces]


def _materials(inp) -> tuple:
    o = _dress(inp)
    return tuple(g.material if o.material is None else o.material for g in inp.outfit.garments)


def _cloth_options(inp) -> st.ClothStageOptions:
    o = _dress(inp)
    return st.ClothStageOptions(materials=_materials(inp), size=o.size, frames=o.frames,
                                static_frames=o.static_frames, character_frames=o.character_frames,
                                quality=o.quality)


def _cloth_constants() -> dict:
    from .solve import sewing, transition, waistband
    from .solve.cloth import unclip

    return {"quality": st.QUALITY, "sew_frames": sewing.SEW_FRAMES,
            "cover": [transition.COVER_MARGIN, transition.COVER_FRAMES, transition.COVER_REACH, transition.COVER_SMOOTH],
            "unclip": [unclip.UNCLIP_MARGIN, unclip.UNCLIP_ROUNDS, unclip.UNCLIP_MAX_MOVE],
            "raise_arms_max_arm_share": sewing.RAISE_ARMS_MAX_ARM_SHARE, "waist_band": waistband.WAIST_BAND,
            "waist_compliance": waistband.WAIST_COMPLIANCE,
            "bottom_max_upper_share": waistband.BOTTOM_MAX_UPPER_SHARE, "top_band": waistband.TOP_BAND,
            "shoulder_bind": waistband.SHOULDER_BIND, "shoulder_reach": waistband.SHOULDER_REACH,
            "shoulder_compliance": waistband.SHOULDER_COMPLIANCE, "shoulder_lift_only": waistband.SHOULDER_LIFT_ONLY, **_box_constants()}


def _materials_files(opts):
    from .solve.cloth.materials import MATERIALS_PATH, MATERIALS_SCHEMA_PATH

    return (MATERIALS_PATH, MATERIALS_SCHEMA_PATH)


def _scene(inp, deps, opts) -> st.ClothScene:
    return st.ClothScene.build(inp.outfit, opts.materials, opts.size, opts.quality, deps["garment_corr"], inp.body,
                               solver=opts.solver)


def _frames(deps, stage: str):
    """The solver's per-frame ``progress(frame, n_frames)`` for ``stage`` (None where the
    caller's deps carry no progress reporter, e.g. a plain dict)."""
    report = getattr(deps, "progress", None)
    return report.frame_callback(stage) if report is not None else None


def _run_cloth(inp, deps, opts):
    return st.drape(_scene(inp, deps, opts), deps["garment_fit"], deps["character_fit"], inp.character, inp.body,
                    opts, deps["garment_corr"], sdf=lambda: deps["character_sdf"], progress=_frames(deps, "cloth"))


def _run_cloth_resize(inp, deps, opts):
    _, prev = inp.resize_from
    return st.settle_resized(_scene(inp, deps, opts), prev, deps["character_fit"], inp.character, inp.body,
                             sdf=lambda: deps["character_sdf"], progress=_frames(deps, "cloth_resize"))


def _garment_corr_options():
    from .correspond.garment_to_proxy import GarmentCorrOptions

    return GarmentCorrOptions()


def _body_corr_options(inp):
    from .correspond.body_to_proxy import BodyCorrOptions

    # "auto" measures like "check" (same key): facing_runner turns a character the check refuses
    return BodyCorrOptions(check_facing=_dress(inp).facing != "as_given")


def _humanoid_constants() -> dict:
    from .correspond.types import REJECTED_PAIR_WEIGHT
    from .solve import humanoid

    return {"min_pairs": humanoid.MIN_RELIABLE_PAIRS, "chamfer": humanoid.NOT_HUMANOID_CHAMFER,
            "upright": humanoid.UPRIGHT_MIN_HEIGHT_RATIO, "rejected_pair_weight": REJECTED_PAIR_WEIGHT}


def _box_constants() -> dict:
    from .solve.cloth.rest import BRIDGE_MIN_PIECE_SHARE, SLIVER_FACTOR

    return {"sliver_factor": SLIVER_FACTOR, "bridge_min_piece_share": BRIDGE_MIN_PIECE_SHARE}


def _upright_constants() -> dict:
    from .correspond import body_to_proxy
    from .solve import humanoid

    return {"upright": humanoid.UPRIGHT_MIN_HEIGHT_RATIO, "facing_margin": body_to_proxy.FACING_MARGIN,
            "facing_max_residual": body_to_proxy.FACING_MAX_RESIDUAL}


GARMENT_CORR = Stage(
    "garment_corr", 2, "garment", (), st.GarmentCorrespondence,
    run=lambda inp, deps, o: st.garment_correspondence(inp.outfit.vertices, inp.outfit.faces, inp.body, o.method,
                                                       o.net),
    options=lambda inp: st.CorrespondenceStageOptions(_dress(inp).correspondence, _garment_corr_options()),
    reads=_garment_mesh, files=lambda o: (st.garment_model(),) if o.method == "auto" else ())
GARMENT_FIT = Stage(
    "garment_fit", 4, "garment", ("garment_corr",), st.ProxyFit,
    run=lambda inp, deps, o: st.fit_garment(inp.outfit.vertices, inp.outfit.faces, deps["garment_corr"], inp.body, o),
    options=lambda inp: st.GarmentFitStageOptions(), reads=_garment_mesh,
    constants=lambda: dict(_box_constants(), retry_clipping=st.FIT_RETRY_CLIPPING,
                           retry_cloth_inside=st.FIT_RETRY_CLOTH_INSIDE, fit_touch=st.FIT_TOUCH))
BODY_CORR = Stage(
    "body_corr", 2, "character", (), st.BodyCorrespondence,
    run=lambda inp, deps, o: st.body_correspondence(inp.character.vertices, inp.character.faces, inp.body, o.method,
                                                    o.net),
    options=lambda inp: st.CorrespondenceStageOptions(_dress(inp).correspondence, _body_corr_options(inp)),
    reads=_character_mesh, files=lambda o: (st.body_model(),) if o.method == "auto" else (),
    constants=_upright_constants)
CHARACTER_FIT = Stage(
    "character_fit", 1, "character", ("body_corr",), st.ProxyDFit,
    run=lambda inp, deps, o: st.fit_character(inp.character.vertices, inp.character.faces, deps["body_corr"],
                                              inp.body, o),
    options=lambda inp: st.CharacterFitStageOptions(), reads=_character_mesh, constants=_humanoid_constants)
CHARACTER_SDF = Stage(
    "character_sdf", 4, "character", (), st.CharacterSDF,
    run=lambda inp, deps, o: st.CharacterSDF.build(inp.character, o.voxel),
    options=lambda inp: st.SDFStageOptions(), reads=_character_mesh, reads_body=False, lazy=True)
CLOTH = Stage(
    "cloth", 11, "pair", ("garment_corr", "garment_fit", "character_fit", "character_sdf"), st.ClothResult,
    run=_run_cloth, options=_cloth_options,
    reads=lambda inp: inp.outfit.key_items() + _character_mesh(inp),
    files=_materials_files, constants=_cloth_constants)
CLOTH_RESIZE = Stage(
    "cloth_resize", 9, "pair", ("garment_corr", "character_fit", "character_sdf"), st.ClothResult,
    run=_run_cloth_resize, options=_cloth_options,
    reads=lambda inp: inp.outfit.key_items() + _character_mesh(inp) + [inp.resize_from[0]],
    files=_materials_files, constants=lambda: dict(_cloth_constants(), resize_frames=st.RESIZE_FRAMES))

#: every stage, in an order where each comes after the stages it consumes
GRAPH = (GARMENT_CORR, GARMENT_FIT, BODY_CORR, CHARACTER_FIT, CHARACTER_SDF, CLOTH, CLOTH_RESIZE)
STAGES = {s.name: s for s in GRAPH}


def plan(inp: Inputs) -> tuple:
    """The stages a dress (or, with ``inp.resize_from``, a resize) runs, in graph order."""
    last = "cloth_resize" if inp.resize_from is not None else "cloth"
    return tuple(s for s in GRAPH if s.scope != "pair" or s.name == last)


def scope_stages(scope: str) -> tuple:
    """The stages of one scope ("garment", "character" or "pair"), in graph order."""
    if scope not in SCOPES:
        raise ValueError(f"scope must be one of {SCOPES}, got {scope!r}")
    return tuple(s for s in GRAPH if s.scope == scope)


def consumers(name: str) -> tuple:
    """Names of the stages that consume ``name``, directly or not."""
    out = []
    for s in GRAPH:
        if name in s.consumes or any(d in out for d in s.consumes):
            out.append(s.name)
    return tuple(out)


# ----------------------------------------------------------------------------- running it

class Runner:
    """Runs a plan on one :class:`Inputs` with a :class:`sdk.cache.StageCache`: each stage is
    loaded from the cache or run once, its consumed results resolved on access."""

    def __init__(self, inp: Inputs, cache, stages=None):
        self.inp = inp
        self.cache = cache
        self.stages = tuple(stages or plan(inp))
        self.keys = keys(inp, self.stages)
        self._results: dict = {}

    def get(self, name: str):
        if name not in self._results:
            s = STAGES[name]
            deps = _Deps(self, s.consumes)
            self._results[name] = self.cache.run(name, self.keys[name], s.result,
                                                 lambda: run_stage(s, self.inp, deps))
        return self._results[name]

    def run(self) -> dict:
        """{name: result} of every stage that is not lazy (lazy ones appear once read)."""
        for s in self.stages:
            if not s.lazy:
                self.get(s.name)
        return dict(self._results)


@dataclass
class CharacterFacing:
    """The character's measured facing: ``yaw_deg`` about the vertical axis (degrees, +z towards
    +x; a multiple of 90, 0 = faces +z as the SDK expects)."""

    yaw_deg: float


def facing_runner(inp: Inputs, cache, stages=None) -> tuple[Runner, float]:
    """The runner of ``inp``'s plan and the character's yaw (degrees) it corrected.

    With ``options.facing == "auto"`` a character that the body stage measures as turned about
    the vertical axis (it refuses it with CharacterFacingError) is run turned to face +z: the
    runner's inputs hold the turned character, and the caller turns the drape back by the
    returned yaw. The measured yaw is kept (in memory and on disk) under the body stage's key of
    the character as given, so a resize or a second garment does not measure it again. Other
    modes, and a character that faces +z, run as given (yaw 0); the body stage that measured it
    is then already resolved in the returned runner."""
    from .errors import CharacterFacingError
    from .geometry import turned_y

    runner = Runner(inp, cache, stages)
    if _dress(inp).facing != "auto" or inp.character is None:
        return runner, 0.0

    def measure():
        try:
            runner.get("body_corr")
        except CharacterFacingError as e:
            return CharacterFacing(float(e.yaw_deg))
        return CharacterFacing(0.0)

    yaw = cache.derived("facing", runner.keys["body_corr"], CharacterFacing, measure).yaw_deg
    if yaw == 0:
        return runner, 0.0
    ch = inp.character
    turned = dataclasses.replace(ch, mesh=ch.mesh.with_vertices(turned_y(ch.vertices, -yaw)))
    return Runner(dataclasses.replace(inp, character=turned), cache, stages), yaw


class _Deps(Mapping):
    """The consumed results of one stage, each resolved (loaded or run) when first read."""

    def __init__(self, runner: Runner, names: tuple):
        self.runner = runner
        self.names = names

    @property
    def progress(self):
        """The run's progress reporter (:class:`sdk.progress.Progress`): stages that take long
        report their frames through it."""
        return self.runner.cache.progress

    def __getitem__(self, name):
        if name not in self.names:
            raise KeyError(f"stage does not consume {name!r}")
        return self.runner.get(name)

    def __iter__(self):
        return iter(self.names)

    def __len__(self):
        return len(self.names)
