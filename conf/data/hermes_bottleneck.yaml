# The HERMES bottleneck 2009_AO_300 (Jülich; see ../shared/data/real/README.md): a 6.25 m wide area
# walked along +y into a 3.0 m wide, 1.06 m long bottleneck at y = 0. Walls and the two wall blocks
# beside the bottleneck come from the JuPedSim geometry file (crowd_pinn/data/geometry.py).
#   crowd-pinn-train data=hermes_bottleneck
kind: trajectories
name: hermes_bottleneck
root: ${oc.env:CROWD_PINN_REAL_DATA_BOTTLENECK,${paths.real_data}/hermes-2009-bottleneck-ao300}
run: traj_AO_300.txt
geometry: geo_AO_300.xml
walkable_area: null
boundaries: null
format: txt                 # see hermes_corridor.yaml
unit: m                     # this file is in metres, with a header
fps: 16
walking_direction: "+y"
box: {x: [-2.25, 4.0], y: [-5.0, 2.0]}   # upstream area, the bottleneck and 1.5 m behind it (file coordinates, m)
frames: [100, 900]          # frames 0-958 exist; the first and last 100 are the crowd filling and leaving
slice_frames: 8             # 0.5 s per slice
grid_size: 0.25
density_method: gaussian
gaussian_width: 1.0
boundary_data: doors        # door sensors on the open sides' lines | kernel (see hermes_corridor.yaml)
door_time_width: 1.0        # s
door_line_width: 0.5        # m
frame_step: 4
rho_max: 8.0                # persons/m^2 at rho = 1: above the 6.0 /m^2 measured upstream (Weidmann's 5.4 is exceeded here)
v_max: 1.34
n_observations: null
heldout_fraction: 0.1
heldout_window: null       # [ta, tb]: hold out every observation in this time window instead (a forecast)
cache_dir: null
