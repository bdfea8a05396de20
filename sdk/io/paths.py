"""Path safety for everything the SDK writes: output folders and files are checked before any
heavy work runs, and an output never lands on an input file (compared by real path, so a
symlink or ``a/../b`` spelling of an input is caught too).

Every check raises :class:`OptionsError` whose message starts with the option or field that
named the path (``--output``, ``outfits[0].name``...), so a CLI or plugin can show it as is.
"""
from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable

from ..errors import OptionsError

__all__ = ["real", "refuse_overwrite_input", "refuse_outputs_over_inputs", "check_output_dir",
           "check_output_file", "output_stem"]


def real(path) -> str:
    """Canonical absolute path (symlinks resolved, also of a not-yet-existing tail)."""
    return os.path.realpath(os.path.abspath(os.fspath(path)))


def refuse_overwrite_input(outputs, inputs: Iterable, option: str = "output") -> None:
    """Raise OptionsError when any output path (a path, a list, or a {kind: path} dict) is, by
    real path, one of ``inputs`` (paths of files the run reads)."""
    outs = outputs.values() if isinstance(outputs, dict) else ([outputs] if isinstance(outputs, (str, os.PathLike))
                                                               else outputs)
    ins = {real(p): os.fspath(p) for p in inputs if p is not None}
    for o in outs:
        hit = ins.get(real(o))
        if hit is not None:
            raise OptionsError(f"{option}: {os.fspath(o)} would overwrite the input file {hit}; "
                               "inputs are never modified")


def _nearest_existing(path: str) -> str:
    p = path
    while not os.path.lexists(p):
        parent = os.path.dirname(p)
        if parent == p:
            break
        p = parent
    return p


def check_output_dir(path, option: str = "--output", create: bool = True) -> str:
    """Make sure ``path`` is (or can become) a writable folder; returns its real path.

    With ``create`` the folder is made (as the run would) and a probe file is written and
    removed, which is the only test that also holds for root and read-only mounts.
    """
    p = real(path)
    if os.path.exists(p) and not os.path.isdir(p):
        raise OptionsError(f"{option}: {os.fspath(path)} exists and is not a folder")
    anc = _nearest_existing(p)
    if not os.path.isdir(anc):
        raise OptionsError(f"{option}: {os.fspath(path)} cannot be created: {anc} is a file, not a folder")
    if not create:
        if not os.access(anc, os.W_OK | os.X_OK):
            raise OptionsError(f"{option}: {os.fspath(path)} is not writable ({anc} is read-only to this user)")
        return p
    try:
        os.makedirs(p, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".luiviton-probe-", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OptionsError(f"{option}: {os.fspath(path)} is not a writable folder ({e.strerror or e})") from None
    return p


def check_output_file(path, option: str, suffixes: tuple[str, ...] = ()) -> str:
    """An output file path: its folder creatable and writable, not an existing folder, one
    of ``suffixes`` (lower-case, with the dot) when given. Returns its real path."""
    p = real(path)
    if suffixes and os.path.splitext(p)[1].lower() not in suffixes:
        raise OptionsError(f"{option}: {os.fspath(path)} must end in {' or '.join(suffixes)}")
    if os.path.isdir(p):
        raise OptionsError(f"{option}: {os.fspath(path)} is a folder, expected a file path")
    check_output_dir(os.path.dirname(p), option)
    return p


def output_stem(garment_names: list, character_name: str) -> str:
    """The name every file of a dressing result starts with (``sdk.outputs.write_outputs``):
    ``<garment>[+<garment>...]_on_<character>``; mesh names are the input files' stems."""
    return f"{'+'.join(garment_names)}_on_{character_name}"


def refuse_outputs_over_inputs(out_dir, stem: str, inputs: Iterable, option: str = "--output") -> None:
    """Every result file is ``<out_dir>/<stem>.*``: refuse when one of those names is, by real
    path, an input file (also through a symlink already there), whatever formats are asked for."""
    d = real(out_dir)
    ins = {real(p): os.fspath(p) for p in inputs if p is not None}
    taken = [os.path.join(d, e) for e in (os.listdir(d) if os.path.isdir(d) else []) if e.startswith(stem + ".")]
    for q in taken + [r for r in ins if os.path.dirname(r) == d and os.path.basename(r).startswith(stem + ".")]:
        hit = ins.get(real(q))
        if hit is not None:
            raise OptionsError(f"{option}: results in {os.fspath(out_dir)} would overwrite the input file {hit} "
                               f"(as {os.path.basename(q)}); inputs are never modified")
