"""Sec. 4.4, Fig. 6b: a passive 10-section arm (30 DoF) from a random start pose, under gravity.

`ArmParameters.uniform(10)`: ten identical sections with the prototype's distal-section values. The
start pose gives sections 1, 3, 6, 7 and 10 random length changes in [0, 0.065] m (seeded) and leaves
the others straight (singular for curve-parametric models), at rest; no input acts. Gravity is the
default g = (0, 0, -9.81) m/s^2, against the arm's Z axis: the arm starts upright, its 1.3 kg are far
more than its elastic moments can hold, so it folds over under its own weight and then swings, the
damping of the actuators slowly taking out the energy. 10 s are simulated; it comes to rest only after
minutes (within 2 % of its travel from ~195 s, 1 mm from ~460 s): ``--stop-time 600`` shows that.
"""
from continuum_arm.scenarios import Scenario, main, random_start_pose

SEED = 6                       # numpy default_rng seed of the start pose
N_SECTIONS = 10
RANDOM_SECTIONS = (1, 3, 6, 7, 10)  # Sec. 4.4: the sections given random start values
L_RANGE = (0.0, 0.065)         # m, Sec. 4.1: the actuators' range

SCENARIO = Scenario(
    name="ten_sections",
    description="Sec. 4.4: passive 10-section arm from a random pose (sections 1, 3, 6, 7, 10) under gravity",
    stop_time=10.0,  # s, a choice (the paper gives none); the run prints its wall time (also in its summary)
    uniform_sections=N_SECTIONS,
    start_values=random_start_pose(SEED, N_SECTIONS, RANDOM_SECTIONS, *L_RANGE),
    reference=("tip[10].x", "tip[10].y", "tip[10].z", "tip[5].x", "tip[5].y", "tip[5].z",
               "tip[1].x", "tip[1].y", "tip[1].z", "q[1]"),
    snapshots=(0.0, 0.5, 1.0, 2.0, 5.0, 10.0),
    animate=True,
    notes=f"seed {SEED}; horizon 10 s chosen",
)

if __name__ == "__main__":
    raise SystemExit(main(SCENARIO))
