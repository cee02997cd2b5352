"""A number field of the dashboard: a dotted setting shown and typed in its display unit (mm,
µm, mA, mN) and sent in SI; pending while typed and not applied, refused with why (see
``web.controls``)."""

from __future__ import annotations

import html
import math
from dataclasses import dataclass, field
from typing import Any


def decimals_for(step_display: float) -> int:
    """Decimals that show a value to its input step (0.001 mm -> 3)."""
    return max(0, -math.floor(math.log10(step_display) + 1e-9)) if step_display > 0 else 3


def display_text(value_si: float, spec: dict[str, Any]) -> str:
    """``17.610 mm``: an SI value in the spec's display unit, to its input step."""
    scale = float(spec.get("display_scale", 1.0))
    digits = decimals_for(float(spec.get("step", 0.0)) * scale)
    return f"{value_si * scale:.{digits}f} {spec.get('display_unit', spec['unit'])}"


def range_text(spec: dict[str, Any]) -> str:
    """``[12.000 mm, 22.000 mm]``: a setting's range in its display unit."""
    return f"[{display_text(spec['min'], spec)}, {display_text(spec['max'], spec)}]"


def range_error(value_si: float, spec: dict[str, Any]) -> str | None:
    """Why ``value_si`` cannot be applied (outside the range, not finite), or None."""
    if not math.isfinite(value_si):
        return "must be a finite number"
    if not spec["min"] <= value_si <= spec["max"]:
        return f"{display_text(value_si, spec)} is outside {range_text(spec)}"
    return None


def derived_now(spec: dict[str, Any], settings: dict[str, Any]) -> bool:
    """Whether a setting (its catalog entry, ``GET /api/rigs``) is derived, shown read-only, under
    the twin's dotted ``settings``: ``derived`` unless its ``freed_by`` switch is on there (the
    twin's own rule: ``twin.catalog.SettingSpec.derived_now``)."""
    freed_by = spec.get("freed_by") or ""
    return bool(spec.get("derived")) and not (freed_by and bool(settings.get(freed_by)))


PENDING_COLOR, REFUSED_COLOR = "#e8590c", "#c92a2a"


@dataclass
class NumberEntry:
    """One number field bound to a dotted setting, typed in its display unit.

    ``shown`` is the display value the field last got from the twin (or the value applied from
    it): the field is *pending* while what it holds differs from it. ``refused`` says why the
    value in the field was not sent (shown under the field until the value is changed)."""

    dotted: str
    group: str  # command kind: "setpoint", "gains", "run"
    spec: dict[str, Any]
    handle: Any
    note: Any = None  # the line under the field: pending or refused
    box: Any = None  # the form holding the field and its note (shown per mode)
    shown: float = math.nan
    refused: str = ""
    refused_value: float = math.nan  # the display value refused (a keystroke that changes it clears the refusal)
    applied_at: float = 0.0
    modes: set[str] = field(default_factory=set)

    @property
    def scale(self) -> float:
        return float(self.spec.get("display_scale", 1.0))

    @property
    def unit(self) -> str:
        return str(self.spec.get("display_unit", self.spec["unit"]))

    def shown_value(self, value_si: float) -> float:
        return round(value_si * self.scale, decimals_for(float(self.spec.get("step", 0.0)) * self.scale))

    @property
    def typed(self) -> float:
        """What the field holds, in display units."""
        return float(self.handle.value)

    @property
    def pending(self) -> bool:
        """Typed, not applied (and not refused)."""
        return not self.refused and self.typed != self.shown

    def note_html(self) -> str:
        """The line under the field: a pending value, a refused one, or nothing."""
        unit = "" if self.unit in ("1", "") else f" {self.unit}"
        twin = f"the twin: {html.escape(display_text(self.shown / self.scale, self.spec))}" if math.isfinite(self.shown) else ""
        if self.refused:
            return (f"<div style='color:{REFUSED_COLOR};font-size:0.8em'><b>refused</b>, not sent: {html.escape(self.refused)}"
                    + (f"; {twin}" if twin else "") + "</div>")
        if self.pending:
            return (f"<div style='color:{PENDING_COLOR};font-size:0.8em'><b>pending</b> {self.typed:g}{html.escape(unit)}: "
                    "Enter applies it" + (f" ({twin})" if twin else "") + "</div>")
        return ""
