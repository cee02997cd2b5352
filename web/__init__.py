"""maglev-twin's browser dashboard (viser)."""
