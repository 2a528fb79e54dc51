"""Training stages (NeRF-H, DFNet, DFNet_dm), their losses and checkpointing."""
