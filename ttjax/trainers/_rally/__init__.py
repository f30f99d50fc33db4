"""The rally trainer's parts, one job per module (ttjax.trainers.rally is the task module that uses them)."""
