# The paper's 3-D scenario (configs/paper_3d.yaml, every other key identical: tests/test_comm.py)
# with 30 % independent (Bernoulli) message loss on every neighbour link and on the leader's
# broadcast.
name: comm_loss30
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
leader: {kind: helix, radius: 20.0, rate: 0.1, climb: 0.1, center: [0.0, 0.0, 0.0]}
disturbance:
  - {kind: paper}           # Section 4.1, the same for every UUV
controller:
  gains: {c1: 1.0, c2: 2.0, mu1: 1.0, mu2: 2.0}          # Table 1
  apf: {beta: 5.0, beta_bar: 2.0, kind: paper}            # Table 1; bounded, as published (docs/PAPER.md §3)
  smdo: {m: 3, n: 5, lambda1: 1.0, lambda2: 1.0, K: 1.1}  # Section 4.1
communication:               # uuv_marl.config.CommunicationConfig (README: Scenario features)
  neighbours:
    loss: {kind: bernoulli, rate: 0.3}    # each message lost with probability 0.3
  leader:
    loss: {kind: bernoulli, rate: 0.3}
