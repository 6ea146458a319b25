"""Sec. 5.4, Fig. 9-10: planar dynamics, the three sections bent one after the other in the y = 0 plane.

Pressure steps to l33 (p[9], 6 bar at 0 s), l22 (p[5], 5 bar at 3.2 s) and l11 (p[1], 5 bar at 7.55 s),
held to the end; the FMU rate limits them to 12.5 bar/s (Sec. 5.1). With the joint rotations of pi/3
these three actuators all lie in the x-z plane, so the arm stays in y = 0. Run:
``continuum-arm scenario planar_bending`` or ``python -m continuum_arm.scenarios.catalog.planar_bending``.
"""
from continuum_arm.scenarios import InputEvent, Scenario, main

SCENARIO = Scenario(
    name="planar_bending",
    description="Sec. 5.4: l33 6 bar at 0 s, l22 5 bar at 3.2 s, l11 5 bar at 7.55 s (planar)",
    stop_time=12.0,  # s, Fig. 9
    events=(
        InputEvent(0.0, "p[9]", 6.0, "l33: 6 bar"),
        InputEvent(3.2, "p[5]", 5.0, "l22: 5 bar"),
        InputEvent(7.55, "p[1]", 5.0, "l11: 5 bar"),
    ),
    reference=("tip[1].x", "tip[1].z", "tip[2].x", "tip[2].z", "tip[3].x", "tip[3].z", "q[1]", "q[5]", "q[9]"),
    snapshots=(0.5, 3.2, 5.0, 7.55, 9.0, 11.4),  # 11.4 s: the pose of Fig. 10
    animate=True,
    view=(12.0, -90.0),  # looking along +y at the x-z plane of the motion
)

if __name__ == "__main__":
    raise SystemExit(main(SCENARIO))
