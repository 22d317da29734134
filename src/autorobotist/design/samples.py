"""A few hand-made 5×5 sample bodies (glyphs: . empty, R rigid, S soft, H/V actuators)."""

from __future__ import annotations

from autorobotist.design.body import Body

SAMPLES: dict[str, str] = {
    "biped": """
        RRRRR
        RHHHR
        RV.VR
        RV.VR
        HH.HH
    """,
    "block": """
        SSSSS
        SHHHS
        SVVVS
        SHHHS
        SSSSS
    """,
    "crawler": """
        .....
        .....
        RRRRR
        HVHVH
        HVHVH
    """,
    "tripod": """
        .RRR.
        .VVV.
        RHHHR
        V.V.V
        V.V.V
    """,
}


def sample(name: str) -> Body:
    """A named sample body; raises KeyError listing the names."""
    if name not in SAMPLES:
        raise KeyError(f"unknown sample body {name!r}; known: {sorted(SAMPLES)}")
    return Body.from_text(SAMPLES[name])
