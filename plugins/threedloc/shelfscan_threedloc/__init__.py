"""3DLoc for shelfscan: 3D localization of boxes carrying three orthogonal RFID tag arrays.

Zhang, Xie, Bu, Wang, Wu, Lu, *3-Dimensional Localization via RFID Tag Array*. One module per step:
``aoa`` (Eq. 2-3), ``cotline`` (Theorem 1, Eq. 4, 6), ``suppression`` (Algorithm 1), ``arrays``
(flip state and target array, Sec. III-C-1, IV-C-1, Eq. 7), ``array_fit`` (Eq. 5, 8, Fig. 6; solved
by ``small_lsq``), ``centroid`` (Eq. 9) and ``plugin`` (Algorithm 2, the shell the core calls).
"""

__version__ = "0.2.0"
