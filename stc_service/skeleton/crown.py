"""The head's tip on the crown when the extremity found lies in the face.

The head extremity is the persistent maximum of geodesic distance from the body's centre.
On a body with a deep chest (the muscular heavy man walking, a kick's forward lean) the
way from the centre to the chin runs over the chest and is longer than the way to the
crown, so the maximum sits in the face: its ring a few centimetres in is no head
(``segment.tip_girth`` finds it hardly wider than a hand), and every head ring, the head
joint and the neck line measured from it land 15-20 cm forward and low.  The crown is
the point of the head farthest from the feet along the surface.
"""

from __future__ import annotations

import numpy as np

REGION_FRACTION = 0.25
"""head-scale units round the old tip to look in: the whole head, from a tip in the face
(chosen on the six protocol frames whose tip lay in the face: 0.2-0.3 find the same crown
on all but one, 0.1 none)"""


def crown_tip(head_distance: np.ndarray, feet_distance: np.ndarray, scale: float) -> int | None:
    """The vertex within ``REGION_FRACTION`` of ``scale`` of the head tip that lies
    farthest from the feet, or None when there is none.

    head_distance : (N,) float, geodesic distance from the current head tip (metres);
    feet_distance : (N,) float, the sum of the two feet's geodesic distances; scale : the
    head scale (metres).  Whichever way the body stands or bends, the crown is the top of
    the body seen from its feet, and the face is not.
    """
    region = (head_distance < REGION_FRACTION * scale) & np.isfinite(feet_distance)
    candidates = np.flatnonzero(region)
    if candidates.size == 0:
        return None
    return int(candidates[np.argmax(feet_distance[candidates])])
