"""Grid cells to 3D points in front of the avatar (docs/design.md, "From cells to the avatar").

The grid is laid around the face as in the video: 14 columns x 12 rows, cell side half the face
detector's box width, 7 cells left and right of the face centre, 3 above and 9 below. In 3D the same
grid stands on a vertical plane in front of the avatar, scaled by the grid face width on the rig (the
detector box a real person of the rig's build would have), seen by the camera as the webcam saw the
signer: image left is world -X, which is the avatar's right (it faces -Y), so the signer's right hand
drives the avatar's right hand.
"""
from dataclasses import dataclass

COLS, ROWS = 14, 12
ORIGIN_LEFT, ORIGIN_UP = 7, 3

# The grid face width on our avatar, in the avatar's head widths (its `sasl_face_width`). The face
# detector's box is 1.2 head widths on the avatar (measured on the corpus renders), and real people's
# heads are about 1.225 times larger against their shoulders than the avatar's (shoulders 1.46 box
# widths wide on real signers, 1.89 on the avatar; the real-look corpus the default model learns from
# renders the avatar with its head scaled 1.15-1.3 for that reason). With the head width alone, every
# cell would land 1.47 times too close to the face: hands at the chest would be put at the chin.
AVATAR_GRID_FACE_PER_HEAD = 1.2 * 1.225


@dataclass
class AvatarFrame:
    face_centre: tuple     # world (x, y, z) of the avatar's face centre
    face_width: float      # metres: the grid face width on the rig (cell side = half of it)
    depth: float = 0.12    # plane distance in front of the face centre (towards -Y), metres
    reach: float = 0.0     # arm reach (0: no clamping)
    shoulders: dict = None  # {"R": (x, y, z), "L": ...} for clamping into reach


def cell_offset(cell):
    """Cell centre relative to the face centre, in cell sides: (right, down) as in the image."""
    if not 1 <= cell <= COLS * ROWS:
        raise ValueError(f"cell {cell} outside 1..{COLS * ROWS}")
    col, row = (cell - 1) % COLS, (cell - 1) // COLS
    return col + 0.5 - ORIGIN_LEFT, row + 0.5 - ORIGIN_UP


def cell_to_world(cell, frame, side=None):
    """World point for a cell. With side ('R' or 'L') and the avatar's reach known, points beyond
    reach are pulled back onto the reach sphere around that shoulder, so IK never overstretches."""
    right, down = cell_offset(cell)
    s = frame.face_width / 2
    x, y, z = frame.face_centre
    p = [x + right * s, y - frame.depth, z - down * s]
    if side and frame.reach > 0 and frame.shoulders and side in frame.shoulders:
        sx, sy, sz = frame.shoulders[side]
        d = [p[0] - sx, p[1] - sy, p[2] - sz]
        n = (d[0] ** 2 + d[1] ** 2 + d[2] ** 2) ** 0.5
        limit = 0.98 * frame.reach
        if n > limit:
            p = [sx + d[0] * limit / n, sy + d[1] * limit / n, sz + d[2] * limit / n]
    return tuple(p)


def world_to_cell(point, frame):
    """The cell under a world point, seen straight on the grid plane (its y is ignored), or None
    outside the grid: the inverse of cell_to_world without reach clamping."""
    s = frame.face_width / 2
    x, _, z = frame.face_centre
    right = (point[0] - x) / s
    down = (z - point[2]) / s
    col = int((right + ORIGIN_LEFT) // 1)
    row = int((down + ORIGIN_UP) // 1)
    if not (0 <= col < COLS and 0 <= row < ROWS):
        return None
    return row * COLS + col + 1
