# The 2-D counterpart of paper_3d: the paper's scenario (Section 4, Table 1) restricted to the
# horizontal plane, D = 3 degrees of freedom (x, y, psi). The paper's abstract claims 2-D
# simulations but gives no 2-D data, so the reduction below is CHOSEN: positions keep the
# paper's x, y and psi; the leader is the helix's horizontal circle; the disturbance takes the
# paper's channels 1, 2 and 5 (x, y, psi). Graph, theta, gains and radii are the paper's.
name: paper_2d
dim: 2                      # 3 DOF: x, y, psi (yaw)
n_vehicles: 4
dt: 0.01                    # CHOSEN: as paper_3d
max_cycles: 3000            # CHOSEN: 30 s, as paper_3d
collision_radius: 0.3       # r_c (Table 1)
safety_radius: 0.8          # r_s (Table 1)
tau_max: 60.0               # CHOSEN: as paper_3d
initial:
  positions:                # Section 4's (x, y, psi)
    - [-10.0, 10.0, 0.0]
    - [0.0, -10.0, 0.0]
    - [0.0, 0.0, 0.0]
    - [-5.0, -5.0, 0.0]
  velocities: null          # zero (Section 4)
  noise: 0.0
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
    - [-0.6, -0.6]
    - [0.6, -0.6]
    - [0.6, 0.6]
    - [-0.6, 0.6]
  scale: 1.0
leader: {kind: circle, radius: 20.0, rate: 0.1, center: [0.0, 0.0, 0.0]}
disturbance:
  - {kind: paper}           # Section 4.1, channels 1, 2 and 5 (x, y, psi)
controller:
  gains: {c1: 1.0, c2: 2.0, mu1: 1.0, mu2: 2.0}          # Table 1
  apf: {beta: 5.0, beta_bar: 2.0, kind: paper}            # Table 1; the paper's bounded potential
  smdo: {m: 3, n: 5, lambda1: 1.0, lambda2: 1.0, K: 1.1}  # Section 4.1
