"""Sec. 5.5, Fig. 11-12: out-of-plane motion of the mid and distal sections, the base section passive.

Pressure steps to l23 (p[6], 5 bar at 0 s) and l33 (p[9], 3 bar at 3.3 s), held; the base section is
unactuated and bends only under the loads of the others. The paper does not give the length of the
record; 8 s (4.7 s after the last step) is chosen here, enough for the arm to settle.
"""
from continuum_arm.scenarios import InputEvent, Scenario, main

SCENARIO = Scenario(
    name="spatial_two_sections",
    description="Sec. 5.5: l23 5 bar at 0 s, l33 3 bar at 3.3 s, base section unactuated",
    stop_time=8.0,  # s, a choice: the paper gives no horizon for this experiment
    events=(
        InputEvent(0.0, "p[6]", 5.0, "l23: 5 bar"),
        InputEvent(3.3, "p[9]", 3.0, "l33: 3 bar"),
    ),
    reference=("tip[1].x", "tip[1].y", "tip[1].z", "tip[2].x", "tip[2].y", "tip[2].z",
               "tip[3].x", "tip[3].y", "tip[3].z", "q[6]"),
    snapshots=(0.5, 1.5, 3.3, 4.0, 5.5, 8.0),
    notes="horizon 8 s chosen (the paper gives none)",
)

if __name__ == "__main__":
    raise SystemExit(main(SCENARIO))
