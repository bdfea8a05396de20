"""Product defaults shared by the API, the CLI and the cloth stage (a module without imports, so
the CLI's help does not load the pipeline)."""

#: transition frames, proxy fitted inside the garment -> proxy+D fitted to the character (the
#: default of ``DressOptions.frames``). 15 was measured and not kept: on the whole realistic
#: corpus it was at parity (success 21 -> 21 of 44, per-pair changes within the spread of
#: 30 -> 31 frames), but on the demo scene, 7 runs whose inputs were moved by 0-6e-12 m, the
#: cloth caught between arm and torso poked through deeper than 5 mm in 5 of 7 runs (median
#: 13 mm) against 1 of 7 at 30 frames (median 2.2 mm); 20 frames: 2 of 3. See
#: docs/cloth-speed-notes.md (session 7).
TRANSITION_FRAMES = 30
