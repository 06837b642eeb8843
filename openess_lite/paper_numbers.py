"""The paper's numbers (Kong et al., CVPR 2024): Tables 1-4 and the per-class appendix tables.

Copied from the paper's own tables (``../shared/PAPER_TABLES.md``; ``tests/test_paper_numbers.py``
reads every number back from there), all in percent, for display beside the kit's numbers:
:mod:`openess_lite.evaluate` writes Table 1 and the annotation-free per-class table,
:mod:`openess_lite.experiments` Tables 2-4 and the annotation-efficient per-class tables. They are
on real DSEC-Semantic / DDD17-Seg with full-size CLIP models: **not comparable in absolute terms**
with the kit's synthetic numbers. ``None`` = "-" in the paper (not reported).

Keys use the kit's names where the kit has the row: initialisations ``random``, ``maskclip``,
``dense_teacher`` (the paper's FC-CLIP row: the kit's dense teacher stands in for FC-CLIP),
``openess``; columns ``LP``, ``1%``, ``5%``, ``10%``, ``20%``, ``Full``; settings ``frame2voxel``
(the paper's "Voxel Grid"), ``frame2recon`` ("Reconstruction"), ``frame2spike`` ("Spike"). Per-class
IoU lists follow the 11 DSEC classes of :func:`openess_lite.datasets.labels.class_names` (``'dsec11'``).

Pure data (no imports), at the bottom layer, so every layer that shows the paper's numbers reads
this one copy.
"""

# ---------------------------------------------------------------------------------------------
# Table 1: annotation-free, fully-supervised and open-vocabulary ESS; DSEC per-class IoU
# ---------------------------------------------------------------------------------------------

# Table 1's annotation-free block (the methods that use no labels), dataset -> {miou, acc}.
PAPER_TABLE1_ANNOTATION_FREE = {
    'MaskCLIP': {'DDD17-Seg': {'miou': 31.9, 'acc': 81.29}, 'DSEC-Semantic': {'miou': 21.97, 'acc': 58.96}},
    'FC-CLIP': {'DDD17-Seg': {'miou': 51.12, 'acc': 88.66}, 'DSEC-Semantic': {'miou': 39.42, 'acc': 79.2}},
    'OpenESS (best)': {'DDD17-Seg': {'miou': 53.93, 'acc': 90.51}, 'DSEC-Semantic': {'miou': 43.31, 'acc': 86.18}},
}
# Table 1's other blocks: fully-supervised ESS methods, and open-vocabulary ESS (= Table 3's Full column).
PAPER_TABLE1_FULLY_SUPERVISED = {
    'Ev-SegNet': {'DDD17-Seg': {'miou': 54.81, 'acc': 89.76}, 'DSEC-Semantic': {'miou': 51.76, 'acc': 88.61}},
    'E2VID': {'DDD17-Seg': {'miou': 48.47, 'acc': 85.84}, 'DSEC-Semantic': {'miou': 44.08, 'acc': 80.06}},
    'Vid2E': {'DDD17-Seg': {'miou': 56.01, 'acc': 90.19}, 'DSEC-Semantic': {'miou': None, 'acc': None}},
    'EVDistill': {'DDD17-Seg': {'miou': 58.02, 'acc': None}, 'DSEC-Semantic': {'miou': None, 'acc': None}},
    'DTL': {'DDD17-Seg': {'miou': 58.8, 'acc': None}, 'DSEC-Semantic': {'miou': None, 'acc': None}},
    'PVT-FPN': {'DDD17-Seg': {'miou': 53.89, 'acc': 94.28}, 'DSEC-Semantic': {'miou': None, 'acc': None}},
    'SpikingFCN': {'DDD17-Seg': {'miou': 34.2, 'acc': None}, 'DSEC-Semantic': {'miou': None, 'acc': None}},
    'EV-Transfer': {'DDD17-Seg': {'miou': 15.52, 'acc': 51.9}, 'DSEC-Semantic': {'miou': 24.37, 'acc': 63.0}},
    'ESS': {'DDD17-Seg': {'miou': 53.09, 'acc': 88.43}, 'DSEC-Semantic': {'miou': 45.38, 'acc': 84.17}},
    'ESS-Sup': {'DDD17-Seg': {'miou': 61.37, 'acc': 91.08}, 'DSEC-Semantic': {'miou': 53.29, 'acc': 89.37}},
    'P2T-FPN': {'DDD17-Seg': {'miou': 54.64, 'acc': 94.57}, 'DSEC-Semantic': {'miou': None, 'acc': None}},
    'EvSegformer': {'DDD17-Seg': {'miou': 54.41, 'acc': 94.72}, 'DSEC-Semantic': {'miou': None, 'acc': None}},
    'HMNet-B': {'DDD17-Seg': {'miou': None, 'acc': None}, 'DSEC-Semantic': {'miou': 51.2, 'acc': 88.7}},
    'HMNet-L': {'DDD17-Seg': {'miou': None, 'acc': None}, 'DSEC-Semantic': {'miou': 55.0, 'acc': 89.8}},
    'HALSIE': {'DDD17-Seg': {'miou': 60.66, 'acc': 92.5}, 'DSEC-Semantic': {'miou': 52.43, 'acc': 89.01}},
}
PAPER_TABLE1_OPEN_VOCABULARY = {
    'MaskCLIP': {'DDD17-Seg': {'miou': 61.27, 'acc': 90.5}, 'DSEC-Semantic': {'miou': 55.01, 'acc': 89.81}},
    'FC-CLIP': {'DDD17-Seg': {'miou': 62.01, 'acc': 90.68}, 'DSEC-Semantic': {'miou': 55.67, 'acc': 89.97}},
    'OpenESS': {'DDD17-Seg': {'miou': 63.0, 'acc': 91.05}, 'DSEC-Semantic': {'miou': 57.21, 'acc': 90.21}},
}
# Per-class IoU of the annotation-free methods on DSEC-Semantic (the 11 classes of
# datasets.labels.class_names('dsec11'), in that order), with their mIoU and accuracy.
PAPER_PER_CLASS_DSEC = {
    "MaskCLIP": {"miou": 21.97, "acc": 58.96,
                "iou": [26.45, 52.59, 0.2, 0.04, 4.19, 65.76, 2.96, 48.02, 40.67, 0.67, 0.08]},
    "FC-CLIP": {"miou": 39.42, "acc": 79.2,
               "iou": [87.49, 69.68, 14.39, 17.53, 0.29, 71.76, 34.56, 71.3, 63.19, 2.98, 0.5]},
    "OpenESS (best)": {"miou": 43.31, "acc": 86.18,
                      "iou": [92.53, 74.22, 11.96, 0.0, 0.41, 87.32, 55.09, 74.23, 64.25, 7.98, 8.47]},
}

# ---------------------------------------------------------------------------------------------
# Tables 2-4 and the annotation-efficient per-class tables
# ---------------------------------------------------------------------------------------------

# Table 3 (tab:comparative_finetune): setting -> initialisation -> dataset -> column -> mIoU.
PAPER_TABLE3 = {
    'frame2voxel': {
        'random': {
            'DSEC-Semantic': {'LP': 6.7, '1%': 26.62, '5%': 31.22, '10%': 33.67, '20%': 41.31, 'Full': 54.96},
            'DDD17-Seg': {'LP': 12.3, '1%': 52.13, '5%': 54.87, '10%': 58.66, '20%': 59.52, 'Full': 61.06},
        },
        'maskclip': {
            'DSEC-Semantic': {'LP': 33.08, '1%': 33.89, '5%': 37.03, '10%': 38.83, '20%': 42.4, 'Full': 55.01},
            'DDD17-Seg': {'LP': 31.91, '1%': 53.91, '5%': 56.27, '10%': 59.32, '20%': 59.97, 'Full': 61.27},
        },
        'dense_teacher': {
            'DSEC-Semantic': {'LP': 43.0, '1%': 39.12, '5%': 43.71, '10%': 44.09, '20%': 47.77, 'Full': 55.67},
            'DDD17-Seg': {'LP': 54.07, '1%': 56.38, '5%': 58.5, '10%': 60.05, '20%': 60.85, 'Full': 62.01},
        },
        'openess': {
            'DSEC-Semantic': {'LP': 44.26, '1%': 41.41, '5%': 44.97, '10%': 46.25, '20%': 48.28, 'Full': 57.21},
            'DDD17-Seg': {'LP': 55.61, '1%': 57.58, '5%': 59.07, '10%': 61.03, '20%': 61.78, 'Full': 63.0},
        },
    },
    'frame2recon': {
        'random': {
            'DSEC-Semantic': {'LP': 6.22, '1%': 23.95, '5%': 30.42, '10%': 34.11, '20%': 39.25, 'Full': 52.86},
            'DDD17-Seg': {'LP': 13.89, '1%': 45.3, '5%': 52.03, '10%': 53.02, '20%': 54.05, 'Full': 55.56},
        },
        'maskclip': {
            'DSEC-Semantic': {'LP': 27.09, '1%': 30.73, '5%': 36.33, '10%': 40.13, '20%': 43.37, 'Full': 52.97},
            'DDD17-Seg': {'LP': 29.81, '1%': 49.02, '5%': 53.65, '10%': 54.11, '20%': 54.75, 'Full': 56.12},
        },
        'dense_teacher': {
            'DSEC-Semantic': {'LP': 40.08, '1%': 38.99, '5%': 43.34, '10%': 45.35, '20%': 47.18, 'Full': 53.05},
            'DDD17-Seg': {'LP': 52.17, '1%': 51.01, '5%': 54.09, '10%': 54.99, '20%': 55.05, 'Full': 56.34},
        },
        'openess': {
            'DSEC-Semantic': {'LP': 44.08, '1%': 43.17, '5%': 45.58, '10%': 48.94, '20%': 49.74, 'Full': 55.01},
            'DDD17-Seg': {'LP': 53.61, '1%': 52.02, '5%': 55.11, '10%': 55.66, '20%': 56.07, 'Full': 57.01},
        },
    },
}

# Table 3's printed "Improve" row (OpenESS - random), as printed. One printed value disagrees with
# the table's own rows: frame2voxel DSEC LP is printed +33.56, but 44.26 - 6.70 = 37.56.
PAPER_TABLE3_IMPROVE = {
    'frame2voxel': {
        'DSEC-Semantic': {'LP': 33.56, '1%': 14.79, '5%': 13.75, '10%': 12.58, '20%': 6.97, 'Full': 2.25},
        'DDD17-Seg': {'LP': 43.31, '1%': 5.45, '5%': 4.2, '10%': 2.37, '20%': 2.26, 'Full': 1.94},
    },
    'frame2recon': {
        'DSEC-Semantic': {'LP': 37.86, '1%': 19.22, '5%': 15.16, '10%': 14.83, '20%': 10.49, 'Full': 2.15},
        'DDD17-Seg': {'LP': 39.72, '1%': 6.72, '5%': 3.08, '10%': 2.64, '20%': 2.02, 'Full': 1.45},
    },
}

# Table 4 (tab:ablation, DDD17-Seg only): setting -> row -> column -> mIoU.
PAPER_TABLE4 = {
    'frame2voxel': {
        'Random init.': {'LP': 12.3, '1%': 52.13, '5%': 54.87, '10%': 58.66, '20%': 59.52},
        'F2E only': {'LP': 52.6, '1%': 55.41, '5%': 57.07, '10%': 59.77, '20%': 60.21},
        'T2E only': {'LP': 54.11, '1%': 56.77, '5%': 58.95, '10%': 60.12, '20%': 60.99},
        'F2E + T2E': {'LP': 55.61, '1%': 57.58, '5%': 59.07, '10%': 61.03, '20%': 61.78},
    },
    'frame2recon': {
        'Random init.': {'LP': 13.89, '1%': 45.3, '5%': 52.03, '10%': 53.02, '20%': 54.05},
        'F2E only': {'LP': 50.21, '1%': 50.96, '5%': 53.67, '10%': 54.21, '20%': 54.92},
        'T2E only': {'LP': 52.62, '1%': 51.63, '5%': 54.27, '10%': 55.0, '20%': 55.17},
        'F2E + T2E': {'LP': 53.61, '1%': 52.02, '5%': 55.11, '10%': 55.66, '20%': 56.07},
    },
    'frame2spike': {
        'Random init.': {'LP': 12.04, '1%': 10.01, '5%': 20.02, '10%': 25.81, '20%': 26.03},
        'F2E only': {'LP': 15.07, '1%': 14.31, '5%': 21.77, '10%': 26.89, '20%': 27.07},
        'T2E only': {'LP': 16.11, '1%': 14.67, '5%': 22.61, '10%': 27.97, '20%': 29.01},
        'F2E + T2E': {'LP': 16.27, '1%': 14.89, '5%': 23.54, '10%': 28.51, '20%': 29.98},
    },
}

# Appendix tab:per_class_dsec11_efficient_{frame2voxel,frame2recon} (DSEC-Semantic):
# setting -> protocol -> initialisation -> {miou, iou (11 classes), acc}.
PAPER_PER_CLASS_EFFICIENT = {
    'frame2voxel': {
        'LP': {
            'random': {'miou': 6.7, 'iou': [7.85, 3.37, 0.0, 0.0, 0.0, 38.6, 0.0, 23.83, 0.01, 0.0, 0.0], 'acc': 37.94},
            'maskclip': {
                'miou': 33.08,
                'iou': [75.04, 65.06, 4.63, 0.0, 6.47, 77.06, 17.07, 55.89, 52.17, 0.69, 9.78],
                'acc': 76.39,
            },
            'dense_teacher': {
                'miou': 43.0,
                'iou': [92.53, 72.59, 12.43, 0.02, 0.0, 88.14, 52.84, 71.92, 64.02, 10.54, 7.95],
                'acc': 86.0,
            },
            'openess': {
                'miou': 44.26,
                'iou': [93.64, 75.4, 11.82, 1.16, 0.75, 90.29, 57.96, 73.15, 65.36, 9.69, 7.67],
                'acc': 87.55,
            },
        },
        '1%': {
            'random': {
                'miou': 26.62,
                'iou': [81.63, 33.13, 1.77, 0.97, 7.58, 76.81, 17.45, 51.05, 18.64, 0.37, 3.4],
                'acc': 70.04,
            },
            'maskclip': {
                'miou': 33.89,
                'iou': [87.56, 53.24, 2.34, 0.6, 8.92, 81.71, 25.76, 59.37, 42.56, 2.52, 8.24],
                'acc': 77.79,
            },
            'dense_teacher': {
                'miou': 39.12,
                'iou': [91.64, 59.78, 8.93, 0.0, 7.84, 87.58, 46.58, 66.87, 51.3, 4.74, 5.1],
                'acc': 82.12,
            },
            'openess': {
                'miou': 41.41,
                'iou': [93.01, 74.01, 3.21, 10.78, 14.58, 84.5, 34.78, 69.82, 55.12, 4.47, 11.21],
                'acc': 84.41,
            },
        },
        '5%': {
            'random': {
                'miou': 31.22,
                'iou': [77.13, 50.32, 12.36, 1.26, 0.0, 86.03, 41.22, 21.48, 50.67, 2.96, 0.04],
                'acc': 71.38,
            },
            'maskclip': {
                'miou': 37.03,
                'iou': [91.09, 60.52, 4.35, 11.9, 11.73, 81.24, 23.56, 61.77, 45.93, 2.75, 12.45],
                'acc': 79.58,
            },
            'dense_teacher': {
                'miou': 43.71,
                'iou': [92.91, 71.21, 10.84, 0.0, 5.6, 90.11, 57.54, 71.3, 61.04, 11.41, 8.81],
                'acc': 86.38,
            },
            'openess': {
                'miou': 44.97,
                'iou': [93.58, 70.18, 8.44, 18.22, 11.01, 89.72, 57.76, 67.44, 56.06, 9.59, 12.7],
                'acc': 85.46,
            },
        },
        '10%': {
            'random': {
                'miou': 33.67,
                'iou': [85.79, 49.85, 6.78, 8.0, 15.51, 80.78, 25.72, 58.18, 29.97, 0.82, 8.93],
                'acc': 76.69,
            },
            'maskclip': {
                'miou': 38.83,
                'iou': [92.34, 69.96, 3.64, 5.85, 12.98, 82.23, 23.61, 66.39, 53.23, 3.47, 13.46],
                'acc': 82.36,
            },
            'dense_teacher': {
                'miou': 44.09,
                'iou': [93.62, 72.86, 10.88, 0.0, 8.23, 89.81, 57.05, 71.95, 60.64, 9.58, 10.42],
                'acc': 86.66,
            },
            'openess': {
                'miou': 46.25,
                'iou': [93.92, 73.34, 8.13, 18.61, 15.41, 89.03, 52.56, 71.76, 61.71, 9.99, 14.26],
                'acc': 86.72,
            },
        },
        '20%': {
            'random': {
                'miou': 41.31,
                'iou': [91.08, 67.9, 4.68, 17.9, 17.41, 85.11, 43.24, 66.62, 43.95, 5.03, 11.55],
                'acc': 82.99,
            },
            'maskclip': {
                'miou': 42.4,
                'iou': [93.19, 72.49, 5.52, 18.21, 16.17, 84.29, 35.04, 69.44, 54.47, 2.43, 15.15],
                'acc': 84.09,
            },
            'dense_teacher': {
                'miou': 47.77,
                'iou': [91.05, 70.9, 7.04, 21.1, 14.84, 91.13, 64.28, 71.62, 61.73, 13.25, 18.55],
                'acc': 86.95,
            },
            'openess': {
                'miou': 48.28,
                'iou': [94.21, 74.66, 10.49, 20.46, 16.27, 90.15, 57.66, 73.71, 63.95, 11.2, 18.29],
                'acc': 87.57,
            },
        },
    },
    'frame2recon': {
        'LP': {
            'random': {'miou': 6.22, 'iou': [7.55, 5.48, 0.0, 0.0, 0.0, 39.79, 0.0, 15.64, 0.01, 0.0, 0.0], 'acc': 36.6},
            'maskclip': {
                'miou': 27.09,
                'iou': [59.82, 62.14, 1.6, 0.0, 4.54, 69.71, 5.34, 47.85, 38.51, 0.4, 8.12],
                'acc': 70.59,
            },
            'dense_teacher': {
                'miou': 40.08,
                'iou': [89.22, 69.08, 14.62, 26.9, 0.0, 83.14, 21.79, 69.56, 57.78, 7.86, 0.92],
                'acc': 82.7,
            },
            'openess': {
                'miou': 44.08,
                'iou': [88.56, 61.43, 6.05, 21.54, 12.36, 91.43, 63.04, 64.01, 60.52, 6.18, 9.76],
                'acc': 84.48,
            },
        },
        '1%': {
            'random': {
                'miou': 23.95,
                'iou': [76.37, 29.59, 1.73, 0.0, 5.75, 78.12, 9.73, 48.96, 11.56, 0.28, 1.38],
                'acc': 69.2,
            },
            'maskclip': {
                'miou': 30.73,
                'iou': [79.25, 47.26, 0.13, 1.17, 5.04, 78.78, 19.72, 56.13, 43.74, 1.13, 5.7],
                'acc': 74.25,
            },
            'dense_teacher': {
                'miou': 38.99,
                'iou': [87.75, 61.48, 3.47, 4.6, 8.06, 88.96, 55.12, 64.41, 47.16, 3.61, 4.23],
                'acc': 82.9,
            },
            'openess': {
                'miou': 43.17,
                'iou': [87.85, 66.15, 8.82, 21.52, 12.41, 89.36, 55.35, 72.45, 48.76, 3.4, 8.81],
                'acc': 84.56,
            },
        },
        '5%': {
            'random': {
                'miou': 30.42,
                'iou': [80.25, 38.43, 5.5, 13.45, 9.08, 83.45, 30.88, 51.75, 19.53, 0.16, 2.19],
                'acc': 73.65,
            },
            'maskclip': {
                'miou': 36.33,
                'iou': [85.8, 60.43, 2.6, 8.7, 7.47, 83.1, 34.04, 64.8, 39.6, 3.07, 10.0],
                'acc': 80.37,
            },
            'dense_teacher': {
                'miou': 43.34,
                'iou': [88.28, 64.9, 6.94, 20.96, 9.58, 91.18, 62.35, 68.09, 52.39, 4.93, 7.16],
                'acc': 84.93,
            },
            'openess': {
                'miou': 45.58,
                'iou': [89.11, 70.83, 10.92, 20.21, 1.99, 91.04, 60.76, 72.07, 67.91, 12.9, 3.69],
                'acc': 86.93,
            },
        },
        '10%': {
            'random': {
                'miou': 34.11,
                'iou': [81.85, 46.28, 4.87, 11.3, 10.2, 85.32, 43.16, 55.34, 32.72, 1.28, 2.9],
                'acc': 77.48,
            },
            'maskclip': {
                'miou': 40.13,
                'iou': [87.31, 62.54, 4.93, 5.09, 12.86, 88.3, 50.6, 64.74, 55.21, 0.32, 9.51],
                'acc': 83.52,
            },
            'dense_teacher': {
                'miou': 45.35,
                'iou': [89.71, 69.0, 6.64, 22.37, 8.33, 91.2, 64.09, 69.34, 61.73, 7.23, 9.19],
                'acc': 86.29,
            },
            'openess': {
                'miou': 48.94,
                'iou': [90.63, 71.68, 12.41, 29.32, 9.42, 92.53, 66.19, 73.76, 69.03, 10.71, 12.71],
                'acc': 87.84,
            },
        },
        '20%': {
            'random': {
                'miou': 39.25,
                'iou': [87.14, 61.8, 6.77, 3.51, 13.19, 88.53, 56.12, 61.95, 44.65, 1.29, 6.84],
                'acc': 82.51,
            },
            'maskclip': {
                'miou': 43.37,
                'iou': [89.83, 69.8, 7.07, 8.93, 10.67, 88.88, 52.65, 70.71, 60.03, 3.1, 15.39],
                'acc': 85.69,
            },
            'dense_teacher': {
                'miou': 47.18,
                'iou': [91.2, 71.39, 11.53, 24.92, 9.6, 91.58, 63.88, 71.52, 63.44, 7.55, 12.36],
                'acc': 87.07,
            },
            'openess': {
                'miou': 49.74,
                'iou': [91.28, 73.43, 10.69, 27.18, 13.85, 92.84, 67.59, 74.2, 69.22, 10.62, 16.21],
                'acc': 88.26,
            },
        },
    },
}

# Table 2 (tab:pretrain): representation learning methods fine-tuned with full labels; mIoU.
PAPER_TABLE2 = [
    {
        'method': 'Random',
        'venue': '-',
        'backbone': 'ViT-S/16',
        'open_vocabulary': False,
        'DDD17': 48.76,
        'DSEC': 40.53,
    },
    {
        'method': 'MoCoV3',
        'venue': "ICCV'21",
        'backbone': 'ViT-S/16',
        'open_vocabulary': False,
        'DDD17': 53.65,
        'DSEC': 49.21,
    },
    {
        'method': 'IBoT',
        'venue': "ICLR'22",
        'backbone': 'ViT-S/16',
        'open_vocabulary': False,
        'DDD17': 49.94,
        'DSEC': 42.53,
    },
    {
        'method': 'ECDP',
        'venue': "ICCV'23",
        'backbone': 'ViT-S/16',
        'open_vocabulary': False,
        'DDD17': 54.66,
        'DSEC': 47.91,
    },
    {
        'method': 'Random',
        'venue': '-',
        'backbone': 'ViT-B/16',
        'open_vocabulary': False,
        'DDD17': 43.89,
        'DSEC': 38.24,
    },
    {
        'method': 'BeiT',
        'venue': "ICLR'22",
        'backbone': 'ViT-B/16',
        'open_vocabulary': False,
        'DDD17': 52.39,
        'DSEC': 46.52,
    },
    {
        'method': 'MAE',
        'venue': "CVPR'22",
        'backbone': 'ViT-B/16',
        'open_vocabulary': False,
        'DDD17': 52.36,
        'DSEC': 47.56,
    },
    {
        'method': 'Random',
        'venue': '-',
        'backbone': 'ResNet-50',
        'open_vocabulary': False,
        'DDD17': 56.96,
        'DSEC': 57.6,
    },
    {
        'method': 'SimCLR',
        'venue': "ICML'20",
        'backbone': 'ResNet-50',
        'open_vocabulary': False,
        'DDD17': 57.22,
        'DSEC': 59.06,
    },
    {
        'method': 'ECDP',
        'venue': "ICCV'23",
        'backbone': 'ResNet-50',
        'open_vocabulary': False,
        'DDD17': 59.15,
        'DSEC': 59.16,
    },
    {
        'method': 'Random',
        'venue': '-',
        'backbone': 'ResNet-50',
        'open_vocabulary': False,
        'DDD17': 55.56,
        'DSEC': 52.86,
    },
    {
        'method': 'OpenESS',
        'venue': 'Ours',
        'backbone': 'ResNet-50',
        'open_vocabulary': True,
        'DDD17': 57.01,
        'DSEC': 55.01,
    },
    {
        'method': 'Random',
        'venue': '-',
        'backbone': 'E2VID',
        'open_vocabulary': False,
        'DDD17': 61.06,
        'DSEC': 54.96,
    },
    {
        'method': 'OpenESS',
        'venue': 'Ours',
        'backbone': 'E2VID',
        'open_vocabulary': True,
        'DDD17': 63.0,
        'DSEC': 57.21,
    },
]

PAPER_COLUMNS = ("LP", "1%", "5%", "10%", "20%", "Full")

__all__ = ["PAPER_TABLE1_ANNOTATION_FREE", "PAPER_TABLE1_FULLY_SUPERVISED", "PAPER_TABLE1_OPEN_VOCABULARY",
           "PAPER_PER_CLASS_DSEC", "PAPER_TABLE2", "PAPER_TABLE3", "PAPER_TABLE3_IMPROVE", "PAPER_TABLE4",
           "PAPER_PER_CLASS_EFFICIENT", "PAPER_COLUMNS"]
