"""The machinery both trainers share (SymmetryNet's ``symnet train`` and DenseFusion-sym's
``dfsym train``): the training engine, checkpoints, the process group, mixed precision, device
resolution and the training CLI kit. It knows no model: a trainer hands it a task."""
