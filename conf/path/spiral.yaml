# The paper's reference path (§6, Fig. 4a): a vertical spiral at the frame centre.
_target_: cdpr_fk.data.spiral_ground_truth
num_waypoints: 50
radius: 0.5                  # [m]
z_start: 0.8                 # [m]
z_end: 1.6                   # [m]
turns: 2.0
centre: null                 # (x, y) [m] of the axis; null = frame centre (centroid of the exit points)
orientation: [0.0, 0.0, 0.0] # (phi, theta, psi) [rad]; the gravity mode keeps only psi
mode: fixed_tension          # fixed_tension (the paper: one t for all poses, w_e = W(s) t) | gravity (IGSP)
tensions: null               # fixed_tension only: (m,) [N]; null = least-squares gravity tensions at the first pose
