# <run dir>/plots/: hypotheses drawn on the map every few validations (callbacks.plots=null: none)
plots:
  _target_: unitraj_awta.viz.ValidationPlots
  num_plots: 4
  every_n_epochs: 5
  out_dir: ${run_dir}/plots
