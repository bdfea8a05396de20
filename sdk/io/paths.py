"""Path safety: files referenced by inputs stay inside their folder, labels become safe file
names, outputs never replace an input, and unwritable targets are reported before any work.

Every comparison is by real path (symlinks resolved), so a link to an input is the input.
"""
from __future__ import annotations

import os
import re
import tempfile

from ..errors import OptionsError

_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")
_MAX_LABEL = 100


def confined_path(base_dir: str, rel: str) -> str | None:
    """Real path of ``rel`` inside ``base_dir``, or None when it is absolute, has a URI scheme,
    a NUL byte, or resolves (through ``..`` or symlinks) outside ``base_dir``.

    Existence is not checked: callers report refused and unreadable paths alike, so an input
    file cannot be used to probe which paths exist.
    """
    if not isinstance(rel, str) or not rel or "\x00" in rel or os.path.isabs(rel) or _SCHEME.match(rel) \
            or rel.startswith(("\\", "~")):
        return None
    root = os.path.realpath(base_dir)
    p = os.path.realpath(os.path.join(root, rel))
    if p == root or os.path.commonpath([root, p]) != root:
        return None
    return p


def safe_label(name: str, fallback: str) -> str:
    """A label (outfit/character name) as one safe path component: letters, digits, ``.-_+``;
    anything else becomes ``_``; no leading dot, never empty, at most 100 characters."""
    s = "".join(c if c.isalnum() or c in "-_+." else "_" for c in str(name))
    s = s.lstrip(".")[:_MAX_LABEL]
    return s if s.strip("_") else fallback


def is_same_file(a: str, b: str) -> bool:
    """True when ``a`` and ``b`` name the same file (real paths; same inode when both exist)."""
    ra, rb = os.path.realpath(a), os.path.realpath(b)
    if ra == rb:
        return True
    try:
        return os.path.samefile(ra, rb)
    except OSError:
        return False


def check_not_input(out_path: str, inputs, what: str = "output") -> None:
    """Raise :class:`OptionsError` when ``out_path`` is (a link to) one of ``inputs``."""
    for src in inputs:
        if src and is_same_file(out_path, src):
            raise OptionsError(f"{what}: {out_path} is the input file {src}; inputs are never overwritten")


def check_writable_dir(path: str, what: str = "output") -> None:
    """Raise :class:`OptionsError` unless ``path`` is (or can be created as) a writable folder.

    Creates the folder; probes writability with a temporary file so ACLs and read-only mounts
    are caught too, not only permission bits.
    """
    if os.path.exists(path) and not os.path.isdir(path):
        raise OptionsError(f"{what}: {path} exists and is not a folder")
    try:
        os.makedirs(path, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".tmp-probe-", dir=path)
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise OptionsError(f"{what}: cannot write to {path} ({e.strerror or type(e).__name__})") from None


def check_output_file(path: str, what: str, suffixes: tuple[str, ...] = ()) -> None:
    """An output file path: one of ``suffixes`` (lower-case, with the dot) when given, not a
    folder, its folder creatable and writable (:func:`check_writable_dir`)."""
    if suffixes and os.path.splitext(path)[1].lower() not in suffixes:
        raise OptionsError(f"{what}: {path} must end in {' or '.join(suffixes)}")
    if os.path.isdir(path):
        raise OptionsError(f"{what}: {path} is a folder, expected a file path")
    check_writable_dir(os.path.dirname(os.path.abspath(path)), what)


def output_stem(garment_names: list, character_name: str) -> str:
    """The name every file of a dressing result starts with (``sdk.outputs.write_outputs``):
    ``<garment>[+<garment>...]_on_<character>``; mesh names are the input files' stems."""
    return f"{'+'.join(garment_names)}_on_{character_name}"


def check_results_not_inputs(out_dir: str, stem: str, inputs, what: str = "output") -> None:
    """Every result file is ``<out_dir>/<stem>.*``: refuse, before any work and whatever formats
    are asked for, when such a name is an input file (also through a link already there)."""
    d = os.path.realpath(out_dir)
    names = set(os.listdir(d)) if os.path.isdir(d) else set()
    names |= {os.path.basename(p) for p in inputs if p and os.path.dirname(os.path.realpath(p)) == d}
    for n in sorted(names):
        if n.startswith(stem + "."):
            check_not_input(os.path.join(d, n), inputs, what)
