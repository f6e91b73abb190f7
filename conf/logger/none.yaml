# @package _global_
# no experiment logger (metrics.json, history.csv and checkpoints are still written)
logger: null
