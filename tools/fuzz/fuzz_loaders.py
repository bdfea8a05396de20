"""Coverage-guided fuzzing (atheris / libFuzzer) of the mesh and job-file loaders.

    .venv/bin/python tools/fuzz/fuzz_loaders.py TARGET [libFuzzer flags] [CORPUS_DIR ...]

TARGET is obj, gltf (glTF and GLB: inputs starting with the GLB magic are loaded as .glb),
ply or job. Each input is written to a file under /dev/shm (the
loaders take paths, and their path handling is part of what is fuzzed) and loaded; a
:class:`sdk.LuivitonError` is the expected way to refuse it. Anything else (another exception,
a NumPy warning, a hang past -timeout, memory past -rss_limit_mb) is a crash that libFuzzer
saves as ``crash-*`` and that belongs in the malformed-input corpus (tests/make_corpus.py).
Seeds: tools/fuzz/seeds/TARGET (tools/fuzz/make_seeds.py).
"""
from __future__ import annotations

import os
import sys
import tempfile
import warnings

import atheris

EXT = {"obj": ".obj", "gltf": ".gltf", "ply": ".ply", "job": ".json"}
KIND = sys.argv[1] if len(sys.argv) > 1 else ""
# instrument what is fuzzed: the loaders (and, for job files, the schema validator they call)
with atheris.instrument_imports(include=["sdk"] + (["jsonschema"] if KIND == "job" else [])):
    import jsonschema  # noqa: F401  (sdk.schemas imports it lazily: import it here to instrument it)
    from sdk.batch import load_job
    from sdk.errors import LuivitonError
    from sdk.io import load_mesh


def make_target(kind: str):
    work = tempfile.mkdtemp(prefix=f"luiviton-fuzz-{kind}-", dir="/dev/shm" if os.path.isdir("/dev/shm") else None)
    base = os.path.join(work, "input")

    def one_input(data: bytes) -> None:
        path = base + (".glb" if kind == "gltf" and data[:4] == b"glTF" else EXT[kind])
        with open(path, "wb") as f:
            f.write(data)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a NumPy overflow warning is a finding too
            try:
                if kind == "job":
                    load_job(path)
                else:
                    load_mesh(path, what="garment")
            except LuivitonError:
                pass

    return one_input


def main() -> None:
    if KIND not in EXT:
        sys.exit(f"usage: {sys.argv[0]} {{{'|'.join(EXT)}}} [libFuzzer args]")
    kind = sys.argv.pop(1)
    atheris.Setup(sys.argv, make_target(kind))
    atheris.Fuzz()


if __name__ == "__main__":
    main()
