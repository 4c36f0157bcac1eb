"""The engine's colour maps, as the server's `mesh.export` writes them (sRGB as displayed)."""


def deviation_colour(d_um, range_um):
    """Blue (−range) through green (0) to red (+range), 0..1 (`io::deviation_colour`)."""
    t = max(-1.0, min(1.0, d_um / max(range_um, 1e-9)))
    return (0.0, 1.0 + t, -t) if t < 0 else (t, 1.0 - t, 0.0)


def srgb_to_linear(c):
    """One sRGB channel 0..1 to linear light (Blender stores float colours linear)."""
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4
