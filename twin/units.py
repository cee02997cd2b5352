"""Display units: what people read and type (mm, µm, mA, mrad) beside the SI unit every API
uses. A catalog entry names its display unit; clients convert with ``display_scale``."""

from __future__ import annotations

SI_PER_DISPLAY: dict[str, tuple[str, float]] = {
    "mm": ("m", 1e-3), "µm": ("m", 1e-6), "nm": ("m", 1e-9),
    "mm/s": ("m/s", 1e-3), "µm/s": ("m/s", 1e-6), "nm/s": ("m/s", 1e-9),
    "mA": ("A", 1e-3), "µA": ("A", 1e-6),
    "mrad": ("rad", 1e-3), "µrad": ("rad", 1e-6), "nrad": ("rad", 1e-9),
    "mrad/s": ("rad/s", 1e-3), "µrad/s": ("rad/s", 1e-6),
    "mN": ("N", 1e-3), "µN": ("N", 1e-6),
    "mN m": ("N m", 1e-3), "µN m": ("N m", 1e-6),
    "mN m/rad": ("N m/rad", 1e-3), "mN m s/rad": ("N m s/rad", 1e-3),
    "ms": ("s", 1e-3), "µs": ("s", 1e-6),
    "mT": ("T", 1e-3),
    "g": ("kg", 1e-3),
    "µWb": ("Wb", 1e-6), "µWb/A": ("Wb/A", 1e-6),
    "µN m^2/A^2": ("N m^2/A^2", 1e-6),
}
"""Display unit -> (its SI unit, SI value of one display unit). Any SI unit displays as itself."""


def display_scale(si_unit: str, display_unit: str) -> float:
    """Factor from an SI value to its display value (``display = si * factor``): 1000 for m -> mm.

    Raises:
        ValueError: the display unit is not a scaled form of ``si_unit``.
    """
    if display_unit == si_unit:
        return 1.0
    try:
        base, si_per_display = SI_PER_DISPLAY[display_unit]
    except KeyError:
        raise ValueError(f"unknown display unit {display_unit!r} (known: {', '.join(SI_PER_DISPLAY)})") from None
    if base != si_unit:
        raise ValueError(f"display unit {display_unit!r} is in {base!r}, not {si_unit!r}")
    return 1.0 / si_per_display
