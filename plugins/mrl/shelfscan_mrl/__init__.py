"""MRL: localization of RFID tags from phase triads of a moving antenna.

After Liu, Zhang, Jiang, Yang, Li, Cao and Liu, *Accurate Localization of Tagged Objects Using
Mobile RFID-Augmented Robots*, IEEE TMC 20(4), 2021 ("the paper"). Modules, one job each:

- :mod:`.unwrap`   - per-channel profiles, splitting at read gaps, phase unwrapping (Sec. 2.2, 3.3)
- :mod:`.triads`   - triad selection and the closed-form candidate with its Jacobian (Eq. 3-4, 7-8)
- :mod:`.variance` - delta-method variance and the (robust) inverse-variance combination (Eq. 5-6)
- :mod:`.stacked`  - 3D from two parallel sweeps (Sec. 3.2)
- :mod:`.frames`   - sweep-line geometry: which side, separation of two lines
- :mod:`.line_fix` - one tag seen along one sweep -> along-track coordinate and distance from the line
- :mod:`.plugin`   - the thin :class:`~shelfscan_mrl.plugin.MrlLocalizer` shell and its ``Params``

Beyond the paper (each documented where it lives): :mod:`.noise` (per-read phase noise from the
profile), :mod:`.stitch` (dwells of a hopping reader joined into one range profile),
:mod:`.refine` (least-squares polish of each line fix from all reads), :mod:`.floor` (3D: the
two-ray phase model of the floor's reflection), :mod:`.floor_fit` (its joint, multi-start fit to
both lines' phases, vectorised over the tags of a pass), :mod:`.odometry` (odometry
distance-scale self-calibration; off by default).
"""

__version__ = "0.1.0"
