"""Pure maths of the papers' estimation and control laws. Imports numpy, scipy, casadi and osqp only, and no other
package of the project: no I/O, no asyncio, no Zenoh.

Modules: camera_model (pinhole intrinsics and camera mounts, shared by perception and the world's cameras);
formation_shapes, graphs, rigidity (shapes, edge sets, bearing/distance rigidity); so3, reshaping,
pairwise_costs, distributed_gradient (Tron's framework, eq. 5-8 and 13-23); bearing_formation, saturation, leader
(per-agent laws, Tron eq. 7, 18-20, 23); rotation_estimation, bearing_localization (Tron eq. 13-17, 22);
kalman_consensus (poster, Olfati-Saber 2007); cbf_flocking (poster, Ibuki et al. 2020); ibvr (IBVR seed eq. 1-13);
formation_metrics, batch_sim, flocking_sim (ground-truth metrics and vectorised simulators); carry_geometry,
carry_mpc, carry_velocity (the collaborative-carrying thesis, eq. 2.16-4.21, CasADi MPCs).
"""
