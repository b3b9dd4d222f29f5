"""Calibrate a rig's digital twin from recorded bags (`pam-identify`).

| module | what |
|---|---|
| `recording` | a bag's channels as arrays on the plant ticks (any writer of the contract topics); a bag writer |
| `parameters` | dotted parameter names of `plant.params`, their values and schema bounds |
| `replay` | the rig's model driven by a bag's recorded inputs from its recorded initial state |
| `fit` | nonlinear least squares (scipy `least_squares`), standard errors, correlation, identifiability |
| `report` | fit quality per bag, recorded vs simulated plots, the YAML overlay |
| `procedures` | the papers' identifications from bags (CFTOC Eq. 20-23, fuzzy-ESO Eq. 42/43, ZN) |
| `open_loop` | the open-loop pressure law the excitation runs use |
| `cli` | `pam-identify fit / validate / excite / pwa / hysteresis / linearizer` |
"""
