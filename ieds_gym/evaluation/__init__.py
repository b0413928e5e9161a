"""The versioned evaluation suite, the evaluator, statistics and the leaderboard report.

Sits above the envs; never imports ``agents`` or ``baselines`` (the CLI passes policies in).
"""
