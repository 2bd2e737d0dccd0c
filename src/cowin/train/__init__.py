"""Training: the trainer loop, checkpoints, schedules, logging and distributed set-up (§4)."""
