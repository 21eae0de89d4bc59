"""ycb_eval: pose (ADD, ADD-S, AUC) and symmetry (precision-recall) evaluation on YCB-Video."""
