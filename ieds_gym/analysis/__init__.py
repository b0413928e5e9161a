"""Analysis of recorded physical signals: metrics, the scenario runner and its figures.

Sits above the environments (it reads records, never steps physics itself except through the
simulator) and below the benchmark layer; ``plots`` is a leaf that nothing here imports at
module level.
"""
