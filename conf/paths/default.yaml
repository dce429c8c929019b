# Where the data live, written once for every command (each command's defaults list takes it).
# real_data: the folder of the measured runs (the HERMES corridor and bottleneck folders sit in it);
# by default ../shared/data/real beside the launch folder, or $CROWD_PINN_REAL_DATA_DIR.
real_data: ${oc.env:CROWD_PINN_REAL_DATA_DIR,${cwd:}/../shared/data/real}
