"""Torch-free synthetic data generators shared by tests, benches and tools/train_torch/.

Deterministic from a seed, NumPy/SciPy (+ sdk.render for the body views); never shipped with
the runtime (``sdk/`` does not import it). Importable as ``tools.synth`` with the repository root
on the path (pytest puts it there; benches and tools run with ``PYTHONPATH=.``).

    bodies    stylised synthetic characters and their per-pixel labels (body network)
    garments  synthetic garments labelled with proxy surface points (garment network, demo)
    cases     registration cases with known answers (characters, offset garments, box meshes)
    scenes    analytic cloth scenes (sheets, tubes, cylinders, spheres)
"""
