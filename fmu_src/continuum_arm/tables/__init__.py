"""The modal tables: their sympy derivation, their cache, and the tables shipped with the package.

- `symbolic`: the build-time sympy derivation of the modal HTM (Appendix A.2) and of the precomputed
  xi-integrals (Sec. 3.2-3.4), as polynomials in the section coordinates.
- `cache`: loads a table (the shipped one, else the user's cache; derives it once with `symbolic` when
  missing), evaluates it without sympy; `check_order`, the modal order's validation.
- ``generated/``: the shipped tables (``modal_order11.npz``).

Layers it may import: none.
"""
