"""Product defaults shared by the API, the CLI and the cloth stage (a module without imports, so
the CLI's help does not load the pipeline)."""

#: transition frames, proxy fitted inside the garment -> proxy+D fitted to the character (the
#: default of ``DressOptions.frames``). 15 instead of 30 on the whole realistic corpus (44 pairs,
#: same tree and judge): success 21 -> 21 of 44, every pass count equal or +1, medians clipping
#: 0.004 -> 0 %, strain 3.77 -> 3.65 %, half the transition's substeps; its per-pair changes are
#: within the spread of 30 -> 31 frames (a schedule change nothing should notice: success 22,
#: worse by > 10 % on 6 / 8 / 4 pairs in clipping / poke / strain, against 8 / 6 / 3 here)
TRANSITION_FRAMES = 15
