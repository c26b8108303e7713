"""Learning: policies by name, PPO (config and presets, GAE, normalisers, checkpoints, run logs,
the loop), pre-training, evaluation, primitive sets, transfer training. Nothing is imported
eagerly; ``config`` and ``run_folder`` import no torch (the service's API process uses them)."""
