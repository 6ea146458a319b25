"""Sec. 4.4, Fig. 6a: the prototype from the straight (singular) pose under random actuator forces.

Every 0.5-1 s (uniformly drawn) all nine actuator forces tau[k] take new values drawn uniformly in
0-200 N, held until the next change (seeded, so the run is reproducible; data/random_forces_in.csv
keeps the drawn table). The elastic force K(l) l of an actuator at rest has a peak of about 70 N just
above l = 0 (the tanh limit law, Sec. 4.3) that a force must pass to extend it, so forces below it
leave their actuator near l = 0, the others extend it and bend the section towards the shorter side:
the arm bends in every direction, with the decaying oscillations of its passive compliance.
"""
from continuum_arm.scenarios import Scenario, main, random_force_events

SEED = 2016               # numpy default_rng seed of the force table
STOP_TIME = 10.0          # s
HOLD = (0.5, 1.0)         # s, range of the time between force changes
FORCE = (0.0, 200.0)      # N, range of each actuator force

SCENARIO = Scenario(
    name="random_forces",
    description="Sec. 4.4: random actuator forces 0-200 N changing every 0.5-1 s, from the straight pose",
    stop_time=STOP_TIME,
    events=random_force_events(SEED, n_dof=9, stop_time=STOP_TIME, hold=HOLD, force=FORCE),
    reference=("tip[1].x", "tip[1].y", "tip[1].z", "tip[3].x", "tip[3].y", "tip[3].z",
               "q[1]", "q[5]", "q[9]"),
    snapshots=(0.0, 2.0, 4.0, 6.0, 8.0, 10.0),
    notes=f"seed {SEED}, forces {FORCE} N, holds {HOLD} s",
)

if __name__ == "__main__":
    raise SystemExit(main(SCENARIO))
