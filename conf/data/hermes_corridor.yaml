# The HERMES uni-directional corridor (Jülich, 2009; see ../shared/data/real/README.md): a 8 m
# corridor with walls at x = 0 and x = b_cor (file coordinates, m), walked along -y, converted with
# PedPy to density and velocity fields (crowd_pinn/data/trajectories.py). Switch runs with data.run:
#   crowd-pinn-train data=hermes_corridor data.run=uo-300-300-200.txt data.box.x=[0,3.0]
kind: trajectories
name: hermes_corridor
root: ${oc.env:CROWD_PINN_REAL_DATA,${paths.real_data}/hermes-2009-unidirectional-corridor}
run: uo-180-180-070.txt
runs: null                  # [run files] of data.root: crowd-pinn-forecast calibrates on them together (shared
                            # parameters) and forecasts data.run from its own data (transfer); the PINN fits data.run
format: txt                 # PedPy 1.5's loaders: txt | jupedsim_sqlite | ped_data_archive_hdf5 | vadere | pathfinder_csv
                            # | pathfinder_json | crowdit | viswalk | auto (from the extension)
unit: cm                    # the corridor files are in centimetres, without a header (null: from the header)
fps: 16
walking_direction: "-y"     # rotated so that it becomes +x (auto: from the pedestrians' mean displacement)
box: {x: [0.0, 1.8], y: [-4.0, 4.0]}   # the corridor, file coordinates (m)
# the walkable area of PedPy's fundamental-diagram notebook for b_cor = 1.8 (file coordinates, m):
# walls and open ends of the box come from it (crowd_pinn/data/geometry.py); for b_cor = 3.0 move the
# right wall: data.walkable_area with 1.8 -> 3.0 and 2.8 -> 4.0 (see docs/real-data.md)
walkable_area: [[2.8, -6.5], [2.8, -4], [1.8, -4], [1.8, 4], [2.8, 4], [2.8, 8], [-1, 8], [-1, 4], [0, 4], [0, -4], [-1, -4], [-1, -6.5]]
geometry: null              # or a JuPedSim geometry file in data.root (takes precedence)
boundaries: null            # derived from the geometry; set {x_min: open, ...} only without one
frames: steady              # the steady-state window, found in the file (trajectories.steady_window): the
                            # longest run of frames with at least half the maximum count in the box, less
                            # 10 % at each end; for uo-180-180-070 it gives 486-1417, PedPy's notebook
                            # uses 500-1399. Or [first, last] frames.
slice_frames: 4             # frames per time slice (0.25 s: continuity of the kernel fields holds to 10 % at
                            # 0.25 s, to 40 % at 0.5 s, by central differences)
grid_size: 0.2              # m
flux_method: kernel         # density and flux from one Gaussian kernel (data/kernel.py): they satisfy the
                            # trajectories' mass balance; 'profiles' = PedPy's density x speed profiles
boundary_data: doors        # the series along the open sides: doors = door sensors on the side lines (each
                            # crossing's time, place and velocity, data/doors.py; nothing from inside the box)
                            # | kernel = the kernel fields on the side lines (they see 1.7 m into the box)
door_time_width: 1.0        # s, doors: full width at half maximum of the time kernel over the crossings
door_line_width: 0.5        # m, doors: the same along the line
density_method: gaussian    # (profiles only)
min_density: 0.05           # persons/m^2: below it a cell carries no velocity (no observation)
min_pedestrians: 5          # fewer pedestrians in the box and window: refused
gaussian_width: 1.0         # m, PedPy's Gaussian kernel width (full width at half maximum)
frame_step: 4               # individual velocities from positions 4 frames before and after
rho_max: 7.0                # persons/m^2 at rho = 1 (the scale: kernel densities reach 5.7 /m^2 on
                            # uo-180-180-095, above Weidmann's jam density 5.4)
v_max: 1.34                 # m/s: Weidmann's free walking speed
n_observations: null        # all converted cells
heldout_fraction: 0.1
heldout_window: null       # [ta, tb]: hold out every observation in this time window instead (a forecast)
cache_dir: null
