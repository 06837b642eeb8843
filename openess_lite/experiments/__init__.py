r"""The kit's experiments: the annotation-free run, and the annotation-efficient protocols, the
F2E / T2E ablation and the superpixel-count study.

:mod:`.annotation_free` is the paper's Table 1 (distil, evaluate zero-shot; ``openess reproduce``).
The paper's second result: what an event network pre-trained by OpenESS (no labels) is worth
once *some* labels are available. Every protocol starts from one of four initialisations of the
same event network:

==================  ====================================================================
``random``          random weights (the floor)
``maskclip``        distilled from the MaskCLIP (ViT teacher) pseudo-labels (T2E alone)
``dense_teacher``   distilled from the dense teacher's pseudo-labels (T2E alone; the kit's
                    stand-in for FC-CLIP)
``openess``         OpenESS pre-training, :math:`L_{F2E} + \alpha L_{T2E}`
==================  ====================================================================

and measures, on the test split, with a point-wise linear classifier on the network's features:

* **linear probing** (LP): the network is frozen; only a per-pixel linear head
  :math:`\hat y = \arg\max_c (W f_{evt}(x, y) + b)_c` is trained, on *all* labels. It measures
  how linearly separable the classes are in the pre-trained features.
* **fine-tuning under a label budget** (1 %, 5 %, 10 %, 20 %) and **full supervision**: the
  whole network and the head are trained with cross-entropy on the labelled samples only.
  As in the paper, the labelled samples are the *first* samples of each sequence
  (:func:`openess_lite.datasets.splits.budget_mask`).

The ablation (the paper's Table 4 layout) pre-trains with F2E only, T2E only, and both, for
each event representation (frame2voxel, frame2recon, frame2spike), and compares them under
linear probing. The superpixel study pre-trains OpenESS with SLIC at M = 25 ... 200 superpixels
per frame (and SAM when a checkpoint is given) and compares them under linear probing.

Everything reuses :mod:`openess_lite.train`: pre-training is :func:`~openess_lite.train.train`
with the distillation methods, fine-tuning is ``method='supervised'`` with ``init_from``; linear
probing fits the model's own ``classifier`` head on frozen features.

============================  ===============================================================
:mod:`.annotation_free`       the main job: method configs, teachers, train, evaluate, export
:mod:`.budgets`               the supervised protocols' data, the label budgets
:mod:`.probe`                 linear probing on frozen features
:mod:`.finetune`              pre-training runs, fine-tuning under a budget, the notebooks' model
:mod:`.study`                 the whole annotation-efficient study, cell by cell
:mod:`.report`                tables (Tables 3 and 4 layouts), figures, merging, reading results
============================  ===============================================================

``openess efficient-study --help`` lists the study's options (``openess reproduce --protocol
efficient`` runs it at its defaults; ``python -m openess_lite.experiments`` lists every experiment's
command). Results go to ``results/``:
``table3_annotation_efficient.{md,json}``, ``table4_ablation.{md,json}``,
``superpixels.{md,json}``, ``efficient.json`` (everything, with configs and timings) and
``figures/miou_vs_budget.png``, ``figures/superpixels.png``.
"""
from .annotation_free import method_configs, run_annotation_free
from .budgets import BUDGETS, budget_mask, labelled_data
from .finetune import (OFFICIAL_EPOCHS, OFFICIAL_LR, checkpoint_from_model, finetune, model_from_checkpoint,
                       official_steps, openess_model, pretrain)
from .paper_tables import PAPER_PER_CLASS_EFFICIENT, PAPER_TABLE2, PAPER_TABLE3, PAPER_TABLE4
from .probe import fit_linear_head, linear_probe, random_model, sample_pixel_features, set_classifier
from .compare import (cell_mean, claim_sentence, column_label, gain_claims, plot_variant, schedule_comparison,
                      still_improving, variant_comparison)
from .report import (ABLATION_INITS, BUNDLED_STUDY, INITS, load_efficient, merge_studies, per_class_markdown,
                     plot_budgets, schedules_markdown, summarize, superpixel_markdown, table3_markdown,
                     table4_markdown, write_efficient)
from .study import PARTS, SUPERPIXEL_COUNTS, EfficientConfig, run_efficient, study_cells

__all__ = ["BUDGETS", "INITS", "ABLATION_INITS", "PARTS", "SUPERPIXEL_COUNTS", "budget_mask", "labelled_data",
           "sample_pixel_features", "fit_linear_head", "set_classifier", "linear_probe", "random_model", "pretrain",
           "model_from_checkpoint", "checkpoint_from_model", "openess_model", "finetune", "official_steps",
           "OFFICIAL_EPOCHS", "OFFICIAL_LR", "EfficientConfig", "run_efficient", "study_cells", "summarize",
           "cell_mean", "table3_markdown", "table4_markdown", "per_class_markdown",
           "superpixel_markdown", "schedules_markdown", "schedule_comparison", "still_improving",
           "variant_comparison", "column_label",
           "plot_budgets", "plot_variant", "write_efficient", "merge_studies",
           "load_efficient", "gain_claims", "claim_sentence", "PAPER_TABLE2", "PAPER_TABLE3", "PAPER_TABLE4",
           "PAPER_PER_CLASS_EFFICIENT", "BUNDLED_STUDY", "method_configs", "run_annotation_free"]
