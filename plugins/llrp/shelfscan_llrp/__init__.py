"""shelfscan-llrp: the live path into shelfscan, from Impinj (LLRP) readers to a pass MCAP.

Licensed GPL-3.0-or-later because it links sllurp (GPL-3.0). The shelfscan core never imports it:
its ``collect`` command arrives through the ``shelfscan.commands`` entry-point group.
"""

__version__ = "0.1.0"
