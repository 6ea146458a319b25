"""Sec. 5.6, Fig. 13-14: out-of-plane motion of all three sections, each in its own bending plane.

Pressure steps to l33 (p[9], 5 bar at 0 s), l23 (p[6], 3 bar at 2.55 s) and l11 (p[1], 3 bar at
5.05 s), held to the end of the 10 s record (Fig. 14).
"""
from continuum_arm.scenarios import InputEvent, Scenario, main

SCENARIO = Scenario(
    name="spatial_three_sections",
    description="Sec. 5.6: l33 5 bar at 0 s, l23 3 bar at 2.55 s, l11 3 bar at 5.05 s",
    stop_time=10.0,  # s, Fig. 14
    events=(
        InputEvent(0.0, "p[9]", 5.0, "l33: 5 bar"),
        InputEvent(2.55, "p[6]", 3.0, "l23: 3 bar"),
        InputEvent(5.05, "p[1]", 3.0, "l11: 3 bar"),
    ),
    reference=("tip[1].x", "tip[1].y", "tip[1].z", "tip[2].x", "tip[2].y", "tip[2].z",
               "tip[3].x", "tip[3].y", "tip[3].z", "q[1]"),
    snapshots=(0.5, 2.55, 3.5, 5.05, 6.5, 10.0),
)

if __name__ == "__main__":
    raise SystemExit(main(SCENARIO))
