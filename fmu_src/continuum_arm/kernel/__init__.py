"""The compiled kernel: all the C of the package and its ctypes binding.

- `binding`: the kernel through ctypes (tables reduced per section, `Model`, `Solver`, the C slaves'
  `Slave`, `payload_propagator`); it loads the extension `continuum_arm.kernel._native` that setup.py
  compiles from the C sources beside it.
- The C sources: the kernel of Algorithm 1 and Eq. 58 (kernel.c), CVODE driving it (solver.c), the FMU
  slaves in C (slave.c, the arm's; payload_slave.c, the payload's; controller_slave.c, the tracking
  controller's) and the FMI layer of the standalone FMUs (fmi2.c), what Windows does differently
  (platform.h, platform_win.c, platform_win_math.c). The slaves are here, not in `fmu`, because setup.py
  compiles them into the same extension as the kernel and the standalone FMUs compile them with it: all
  the C in one folder, one include path.

Layers it may import: none.
"""
