"""ycb_eval: pose (ADD, ADD-S, AUC) and symmetry (precision-recall) evaluation on YCB-Video."""

from symmetrynet.geometry import dense_symmetry_error
from ycb_eval.pose_metrics import add, add_s, auc, format_table, lt_2cm, summarize
from ycb_eval.symmetry_eval import symmetry_records, symmetry_summary
from ycb_eval.symmetry_metrics import PAPER_THRESHOLD, RELEASED_THRESHOLD

__all__ = [
    "PAPER_THRESHOLD",
    "RELEASED_THRESHOLD",
    "add",
    "add_s",
    "auc",
    "dense_symmetry_error",
    "format_table",
    "lt_2cm",
    "summarize",
    "symmetry_records",
    "symmetry_summary",
]
