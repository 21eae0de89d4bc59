"""symmetrynet: symmetry geometry and the SymmetryNet symmetry predictor."""
