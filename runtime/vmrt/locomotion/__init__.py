"""Locomotion: velocity-reference walking for the Nao.

- :mod:`.lipm`   linear inverted pendulum prediction matrices (Herdt et al. 2010, eq. 1-6).
- :mod:`.qp`     a small swappable QP backend protocol (piqp, qpsolvers:<name>).
- :mod:`.mpc`    the walking MPC with automatic footstep placement (Herdt et al. 2010).
- :mod:`.gait`   the step timing / support schedule that feeds the MPC.
- :mod:`.swing`  swing-foot trajectories.
- :mod:`.ik`     whole-body inverse kinematics with PlaCo (feet + CoM hard, trunk + posture soft).
- :mod:`.placo_gait` the alternative pattern generator: PlaCo's footstep planner + walk.
- :mod:`.controller` a 10 ms tick controller: velocity reference + measured state -> joint targets.

The robot model is passed in (a URDF path and a standing posture): the walking plugins
(``vmrt_plugins.walking``) build the controller on the simulator's Nao, and
``vmrt_sim.walk.MujocoWalk`` drives one in MuJoCo without the bus (tests, benchmark).

See docs/locomotion.md.

Conventions: world frame x forward, y left, z up; metres, seconds, radians.
"""
