# A straight line at constant orientation. start/end are (x, y, z) [m] relative to (cx, cy, 0),
# the floor point below `centre`, so the same config fits every frame.
_target_: cdpr_fk.data.line_ground_truth
num_waypoints: 50
start: [-0.5, 0.0, 0.8]
end: [0.5, 0.0, 1.6]
centre: null                 # (x, y) [m]; null = frame centre
orientation: [0.0, 0.0, 0.0] # (phi, theta, psi) [rad]; the gravity mode keeps only psi
mode: fixed_tension          # fixed_tension | gravity
tensions: null               # fixed_tension only: (m,) [N]; null = least-squares gravity tensions at the first pose
