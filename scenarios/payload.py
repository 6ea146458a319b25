"""The arm lifting a 50 g mass with the pressures of Sec. 5.4, as a system of two FMUs.

The payload FMU (a point mass on a spring-damper, `continuum_arm.model.payload`) hangs from tip 3; OSP
libcosim connects the two (tip position and velocity to the payload, its force back to tip[3].Fx..) and
steps both at 2^-9 s. The pressure steps of planar_bending (l33 6 bar, l22 5 bar, l11 5 bar), their times
put on the coupling grid (3.25 s and 7.5 s for the paper's 3.2 s and 7.55 s). Run:
``continuum-arm scenario payload`` or ``python -m continuum_arm.scenarios.catalog.payload``.
"""
from continuum_arm.model.payload import PayloadParameters
from continuum_arm.scenarios import InputEvent, Scenario, main

SCENARIO = Scenario(
    name="payload",
    description="Sec. 5.4 pressures lifting a 50 g mass hung from tip 3 on a spring-damper (two FMUs, libcosim)",
    stop_time=12.0,
    events=(
        InputEvent(0.0, "p[9]", 6.0, "l33: 6 bar"),
        InputEvent(3.25, "p[5]", 5.0, "l22: 5 bar"),
        InputEvent(7.5, "p[1]", 5.0, "l11: 5 bar"),
    ),
    payload=PayloadParameters(),   # 50 g, 100 N/m, 0.9 N s/m, 5 cm rest length
    output_interval=1.0 / 32.0,    # s, a whole number of coupling steps (16)
    reference=("tip[3].x", "tip[3].z", "mass.x", "mass.z", "F.x", "F.z", "q[1]", "q[5]", "q[9]"),
    snapshots=(0.5, 3.25, 5.0, 7.5, 9.0, 11.4),
    view=(12.0, -90.0),   # the motion stays in the x-z plane, as in planar_bending
    notes="event times moved onto the 2^-9 s coupling grid (3.25 s, 7.5 s)",
)

if __name__ == "__main__":
    raise SystemExit(main(SCENARIO))
