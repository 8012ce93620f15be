# The paper's 3-D scenario (configs/paper_3d.yaml: vehicles, graph, gains, disturbance, start) with
# the leader on a straight line (1 m/s along x for 30 s) through a field of six spheres (radius
# 0.4-0.8 m) redrawn at every reset in a 24 m x 5 m x 3 m box around the line. The leader's line
# itself stays 0.3 m clear, but the formation's slots are 0.6 m to either side of it, so the
# followers meet the obstacles: an obstacle contact is a vehicle centre within r_c = 0.3 m of a
# surface, counted apart from the vehicle-vehicle contacts.
name: obstacle_field
dim: 3                      # 5 DOF: x, y, z, theta (pitch), psi (yaw)
n_vehicles: 4
dt: 0.01                    # CHOSEN: no step in the paper; fixed, as sliding modes need (docs/PAPER.md §8)
max_cycles: 3000            # CHOSEN: 30 s, long enough to show convergence (Figs. 9-11)
collision_radius: 0.3       # r_c (Table 1)
safety_radius: 0.8          # r_s (Table 1)
tau_max: 60.0               # CHOSEN: m/s^2; the law peaks at 30.2 (eval_baseline.py max|tau|)
initial:
  positions:                # Section 4 (x, y, z, theta, psi)
    - [-10.0, 10.0, 0.0, 0.0, 0.0]
    - [0.0, -10.0, 0.0, 0.0, 0.0]
    - [0.0, 0.0, -10.0, 0.0, 0.0]
    - [-5.0, -5.0, 0.0, 0.0, 0.0]
  velocities: null          # zero (Section 4)
  noise: 0.0                # eval_baseline --seeds randomizes by overriding this
graph:
  adjacency:                # Section 4
    - [0, 0, 1, 1]
    - [0, 0, 0, 1]
    - [1, 0, 0, 1]
    - [1, 1, 1, 0]
  leader_access: [0, 0, 1, 1]   # theta (Table 1): UUVs 3 and 4 see the leader
formation:
  # CHOSEN (the paper gives no offsets): a counter-clockwise square of side 1.2 m centred on
  # the leader, UUV 1 at (-0.6, -0.6). With it the paper's qualitative results hold: without the
  # APF (variant smdo) pairs come within 2 r_c between about 4.0 s and 5.8 s, like Fig. 8's
  # 4-6 s; with it no pair comes closer than 0.76 m > 2 r_c = 0.6 m (Fig. 7). Found by a search
  # over squares (sides 1.2-2 m, rotations, vehicle-to-corner assignments); docs/PAPER.md §1.
  offsets:
    - [-0.6, -0.6, 0.0]
    - [0.6, -0.6, 0.0]
    - [0.6, 0.6, 0.0]
    - [-0.6, 0.6, 0.0]
  scale: 1.0
leader: {kind: line, start: [0.0, 0.0, 0.0], velocity: [1.0, 0.0, 0.0]}   # CHOSEN: straight through the field at 1 m/s
disturbance:
  - {kind: paper}           # Section 4.1, the same for every UUV
controller:
  gains: {c1: 1.0, c2: 2.0, mu1: 1.0, mu2: 2.0}          # Table 1
  apf: {beta: 5.0, beta_bar: 2.0, kind: paper}            # Table 1; bounded, as published (docs/PAPER.md §3)
  smdo: {m: 3, n: 5, lambda1: 1.0, lambda2: 1.0, K: 1.1}  # Section 4.1
obstacles:                   # uuv_marl.config.ObstaclesConfig (README: Scenario features)
  random:                    # six spheres redrawn at every reset, on the fleet's way
    count: 6
    kind: sphere
    radius: [0.4, 0.8]       # m
    region: [[4.0, 28.0], [-2.5, 2.5], [-1.5, 1.5]]   # m: x along the leader's line, y and z across it
    clearance: 0.3           # m: surfaces stay 0.3 m off the leader's line and the start slots
  nearest: 3                 # the observation carries the 3 nearest obstacles
