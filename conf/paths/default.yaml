# Where caches and runs live. UNITRAJ_DATA_DIR overrides the data root.
data_dir: ${oc.env:UNITRAJ_DATA_DIR,data}
output_dir: outputs
