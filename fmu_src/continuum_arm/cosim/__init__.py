"""Co-simulation: FMUs run by third-party FMI hosts and engines.

- `hosts`: the FMU in fmpy, OSP libcosim and Ecos behind one call, the inputs held as the library holds them.
- `system`: two-FMU systems (the arm with the payload hanging from a section's tip) in libcosim and Ecos.

It talks to built FMUs only, through the hosts, never to the library; of the package it uses only the
shared `names`, the FMUs' names of the tip vectors.

Layers it may import: none.
"""
