"""quadvote: a CAN gateway that votes quadruplex-redundant sensors.

Data flow: frames in (``bus``) -> samples (``codec``) -> one voter bank step
(``voter``) -> outputs -> frames out (``codec``, ``bus``).
"""

__version__ = "0.1.0"
