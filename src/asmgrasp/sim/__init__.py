"""Stage 2: self-supervised top-down grasp trials in MuJoCo (paper section 3.3.2)."""
