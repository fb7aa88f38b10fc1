"""The trained checkpoints shipped with arm-nbv (``default.pt``) and their model card."""
