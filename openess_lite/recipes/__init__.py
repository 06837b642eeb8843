"""Training recipes: how the kit made its bundled weights (run rarely, by command).

Each recipe calls the library and sits above it; nothing in the library imports a recipe.

=====================  ====================================================================
:mod:`.teacher`        ``openess train-teacher``: the two bundled CLIP teachers and their card
:mod:`.teacher_data`   the teacher recipe's frame bank, captions, crops and batches
:mod:`.recon`          ``openess train-recon``: the bundled ReconNet
:mod:`.frame_teacher`  the self-supervised frame teacher (where present)
=====================  ====================================================================

The modules are not imported here, so ``import openess_lite.recipes`` costs nothing and each
command loads only its own recipe.
"""
