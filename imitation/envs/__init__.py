"""The environments: physics behind a seam (``physics``; the native backend ``sim``), the
batch-env base (``base``), features, reference, rewards and PD targets, the task envs, the task
registry (``tasks``) and the Gymnasium wrappers (``vector_env``). Nothing is imported eagerly:
the registry names each env by string."""
