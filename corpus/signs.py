"""Scripted wrist trajectories of the 14 SASL signs of thesis Table 5.6, plus free arm motion.

Pure Python (math and random only): render_sign.py turns the result into keyframes on the avatar's
IK_wrist.R / IK_wrist.L empties; the tests can import it without Blender.

Coordinates: "face units" of the avatar, so that a sign scales with the body. The unit is the
avatar's face width (0.1564 m at body scale 1); the origin is on the body's midline (world x = 0,
y = 0) at the height of the face centre; axes are the world's: +x is the avatar's left (the image's
right), -y is in front of the body (towards the camera), +z is up. The signer's right hand (R) works
at negative x. Landmarks in these units: face front (0, -0.64, 0), chin (0, -0.6, -0.6), shoulder
joints (+-1.12, 0.03, -1.29), upper chest (0, -0.75, -1.75) on the surface, hips at z = -4.1; the arm
reaches 3.5 units from the shoulder; the wrist grid (docs/design.md, "The wrist grid") spans
x = +-3.5 and z = +1.5 .. -4.5.

Each sign is a choreography of key poses per hand with durations (seconds at 1x speed). Between keys
the hand follows a minimum-jerk profile (bell-shaped speed, as human reaching does), optionally
through via points (Catmull-Rom). Natural variation comes from the seeded random source: speed,
amplitude (each key's offset from the sign's centre is scaled), position (a small shift of the
whole sign and jitter on each key), repetition counts, holds, the rest pose, and a smooth
low-amplitude drift on top. The hands are kept out of the region in front of the face, so the face
detector still sees the face.
"""
import math

SIGNS = ("Away", "Bye", "Cracker", "Curtains", "Dress", "Eat", "Left", "Light", "Love", "Right", "Run", "We",
         "Why", "Wide")
FREE = "Free"
ONE_HAND = "OneHand"   # rendered only when asked for (make_corpus.py --signs OneHand)
ALL = SIGNS + (FREE, ONE_HAND)

DESCRIPTIONS = {  # thesis Table 5.6
    "Away": "Move the right hand to and fro away from right side of the body.",
    "Bye": "Waving with the right hand inwards to the left and outwards to the right above right shoulder.",
    "Cracker": "Moving hands from the chest away from each other to the sides.",
    "Curtains": "Moving both hands towards the face and outwards again above respective shoulders.",
    "Dress": "Moving hands from the chest downwards. When reaching below the hips, move hands away from the body.",
    "Eat": "Moving both hands towards the mouth and mimic eating using chopsticks.",
    "Left": "Raise left hand away from the left side of the body.",
    "Light": "Raise right hand above right shoulder just above the head.",
    "Love": "Cross arms in the middle of the upper chest.",
    "Right": "Raise right hand away from the right side of the body.",
    "Run": "Moving both hands on the side of the chest imitating a running movement.",
    "We": "Move right hand to the left side of the chest and across to the right shoulder.",
    "Why": "Move right hand to the left side of the chest and tap twice against chest.",
    "Wide": "Raise right and left hand away from the sides of the body.",
    FREE: "Free random arm motion over the pose space (not a sign).",
    ONE_HAND: "Free signing with the right hand while the left one rests (not a sign).",
}

# Rest position of the right wrist, in face units: a little above the avatar's built rest pose
# (-0.83, -1.34, -3.91), so that resting hands stay inside the wrist grid (whose bottom edge, with the
# face box the detector finds, is about 4.1 face units below the face centre).
REST_R = (-0.83, -1.34, -3.75)
SHOULDER_R = (-1.12, 0.03, -1.29)
REACH = 3.5

# Frame counts of the thesis's videos at 15 frames/s; other rates keep the durations in seconds.
MIN_FRAMES_15, MAX_FRAMES_15 = 51, 161


def canonical(name):
    """The sign's canonical spelling ('wide' -> 'Wide'); ValueError for an unknown sign."""
    for s in ALL:
        if s.lower() == str(name).lower():
            return s
    raise ValueError(f"unknown sign {name!r} (one of: {', '.join(ALL)})")


def mirror(p):
    return (-p[0], p[1], p[2])


def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _mul(a, k):
    return (a[0] * k, a[1] * k, a[2] * k)


def _min_jerk(s):
    s = 0.0 if s < 0.0 else 1.0 if s > 1.0 else s
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def _catmull(p0, p1, p2, p3, t):
    t2, t3 = t * t, t * t * t
    return tuple(0.5 * ((2 * p1[i]) + (-p0[i] + p2[i]) * t + (2 * p0[i] - 5 * p1[i] + 4 * p2[i] - p3[i]) * t2
                        + (-p0[i] + 3 * p1[i] - 3 * p2[i] + p3[i]) * t3) for i in range(3))


class Path:
    """One hand's key poses in time: moves (minimum jerk, optionally through via points) and holds."""

    def __init__(self, start):
        self.segments = []   # (t0, t1, [points]) ; a hold has one point
        self.t = 0.0
        self.pos = tuple(start)

    def move(self, dur, to, via=()):
        pts = [self.pos, *[tuple(v) for v in via], tuple(to)]
        self.segments.append((self.t, self.t + dur, pts))
        self.t += dur
        self.pos = tuple(to)
        return self

    def hold(self, dur):
        self.segments.append((self.t, self.t + dur, [self.pos]))
        self.t += dur
        return self

    def wait_until(self, t):
        if t > self.t:
            self.hold(t - self.t)
        return self

    def at(self, t):
        if not self.segments or t <= self.segments[0][0]:
            return self.segments[0][2][0] if self.segments else self.pos
        for t0, t1, pts in self.segments:
            if t <= t1:
                if len(pts) == 1:
                    return pts[0]
                s = _min_jerk((t - t0) / (t1 - t0) if t1 > t0 else 1.0)
                if len(pts) == 2:
                    return _add(pts[0], _mul(_sub(pts[1], pts[0]), s))
                # Catmull-Rom through all points, parameter spread evenly over the spans
                n = len(pts) - 1
                u = s * n
                k = min(int(u), n - 1)
                p0 = pts[k - 1] if k > 0 else _sub(_mul(pts[0], 2.0), pts[1])
                p3 = pts[k + 2] if k + 2 <= n else _sub(_mul(pts[n], 2.0), pts[n - 1])
                return _catmull(p0, pts[k], pts[k + 1], p3, u - k)
        return self.pos


class _Noise:
    """Smooth drift: a few sinusoids per axis (face units)."""

    def __init__(self, rng, amplitude, fmin=0.15, fmax=1.1):
        self.terms = [[(rng.uniform(fmin, fmax), rng.uniform(0, 2 * math.pi), amplitude * rng.uniform(0.3, 1.0) / 2.0)
                       for _ in range(3)] for _ in range(3)]

    def at(self, t):
        return tuple(sum(a * math.sin(2 * math.pi * f * t + ph) for f, ph, a in axis) for axis in self.terms)


def _near_face(p):
    """True where a wrist would put the hand in front of the face (the detector would lose it)."""
    return abs(p[0]) < 1.05 and p[2] > -1.25 and p[1] < -0.3


def _off_face(p):
    """Keep a wrist from covering the face: in front of the face (|x| < 0.7) it stays below z = -1.2
    (the hand then reaches the chin at most); the ceiling rises smoothly to the sides (|x| 0.7 .. 1.1).
    Continuous in p, so trajectories stay smooth."""
    if p[1] >= -0.3:
        return p
    a = abs(p[0])
    if a >= 1.1:
        return p
    s = 0.0 if a <= 0.7 else (a - 0.7) / 0.4
    ceiling = -1.2 + 4.0 * s * s * (3.0 - 2.0 * s)
    return (p[0], p[1], min(p[2], ceiling))


class Performance:
    """A sign as performed once: wrist positions in face units as functions of time in seconds."""

    def __init__(self, sign, right, left, duration, noise_r, noise_l, params):
        self.sign = sign
        self.right = right
        self.left = left
        self.duration = duration
        self.noise_r = noise_r
        self.noise_l = noise_l
        self.params = params
        self.time_scale = 1.0   # performance seconds per video second
        self.lead = 0.0         # video seconds of extra rest before the performance starts

    def fit(self, seconds, rng=None):
        """Fit the performance into a clip of the given length: a longer clip gets extra rest before
        and after it (split at random), a shorter one plays it faster."""
        if seconds >= self.duration:
            self.time_scale = 1.0
            self.lead = (seconds - self.duration) * (rng.uniform(0.2, 0.8) if rng is not None else 0.5)
        else:
            self.time_scale = self.duration / seconds
            self.lead = 0.0
        return self

    def at(self, t):
        """(right, left) wrist positions at video time t (seconds)."""
        tp = (t - self.lead) * self.time_scale
        r = _off_face(_add(self.right.at(tp), self.noise_r.at(tp)))
        l = _off_face(_add(self.left.at(tp), self.noise_l.at(tp)))
        return r, l


def perform(sign, rng, style=None, look="standard"):
    """Build one performance of sign (canonical name) with the variation drawn from rng (a random.Random).
    style: the subject's {'speed', 'amplitude'} biases. look 'real': Free moves as real signing does
    (_signing_motion) instead of over the whole reachable space."""
    style = style or {}
    sign = canonical(sign)
    speed = style.get("speed", 1.0) * rng.uniform(0.78, 1.28)
    amp = style.get("amplitude", 1.0) * rng.uniform(0.85, 1.15)
    shift = (rng.gauss(0, 0.12), rng.gauss(0, 0.08), rng.gauss(0, 0.15))
    jit = 0.1

    def d(lo, hi):
        """A duration in seconds (random in [lo, hi], divided by the speed)."""
        return rng.uniform(lo, hi) / speed

    def j(p, s=jit):
        return (p[0] + rng.gauss(0, s), p[1] + rng.gauss(0, s * 0.6), p[2] + rng.gauss(0, s))

    # rest pose of this video: hands in front of the belly (as built) or hanging lower at the sides
    if rng.random() < 0.7:
        rest_r = j(REST_R, 0.15)
    else:
        rest_r = j((-1.3, -0.9, -3.85), 0.1)
    rest_l = j(mirror(rest_r), 0.08)

    def place(p, centre):
        """Key pose p of a sign whose centre is centre: amplitude about the centre, shift, jitter."""
        q = _add(centre, _mul(_sub(p, centre), amp))
        return j(_add(q, shift))

    R, L = Path(rest_r), Path(rest_l)
    lead = d(0.15, 0.7) * speed  # the first hold does not scale with speed
    R.hold(lead)
    L.hold(lead + rng.uniform(-0.08, 0.08) if lead > 0.1 else lead)
    lag = rng.uniform(-0.12, 0.12)  # the second hand of a two-handed sign starts a little early or late

    def both(dur, pr, pl, via_r=(), via_l=()):
        R.move(dur, pr, via_r)
        L.move(dur * rng.uniform(0.92, 1.08), pl, via_l)

    def sync():
        t = max(R.t, L.t)
        R.wait_until(t)
        L.wait_until(t)

    if sign == "Away":
        c = (-2.0, -1.45, -2.05)
        near, far = place((-1.25, -1.6, -2.0), c), place((-2.7, -1.25, -2.15), c)
        R.move(d(0.45, 0.8), near)
        for _ in range(rng.choice((2, 2, 3))):
            R.move(d(0.3, 0.5), j(far, 0.08))
            R.move(d(0.3, 0.5), j(near, 0.08))
        R.move(d(0.3, 0.5), j(far, 0.08))
    elif sign == "Bye":
        c = (-1.7, -1.0, -0.35)
        inner, outer = place((-1.2, -1.1, -0.3), c), place((-2.3, -0.95, -0.45), c)
        R.move(d(0.5, 0.85), place(c, c))
        for _ in range(rng.choice((2, 3, 3, 4))):
            half = d(0.18, 0.3)
            R.move(half, j(inner, 0.06))
            R.move(half, j(outer, 0.06))
        R.move(d(0.15, 0.3), j(place(c, c), 0.05))
    elif sign == "Cracker":
        c = (-1.5, -1.4, -1.9)
        chest, side = place((-0.38, -1.65, -1.85), c), place((-2.55, -1.2, -1.95), c)
        both(d(0.5, 0.8), chest, j(mirror(chest), 0.05))
        sync()
        R.hold(d(0.05, 0.2))
        L.hold(R.t - L.t)
        for k in range(rng.choice((1, 1, 2))):
            if k:
                both(d(0.35, 0.6), j(chest, 0.05), j(mirror(chest), 0.05))
            both(d(0.45, 0.8), j(side, 0.08), j(mirror(side), 0.08))
            sync()
            R.hold(d(0.1, 0.35))
            L.hold(R.t - L.t)
    elif sign == "Curtains":
        c = (-1.5, -1.2, -0.5)
        above, face = place((-2.0, -1.0, -0.55), c), place((-1.08, -1.45, -0.45), c)
        both(d(0.55, 0.9), above, j(mirror(above), 0.05))
        sync()
        for _ in range(rng.choice((1, 2, 2))):
            both(d(0.35, 0.6), face, j(mirror(face), 0.05))
            both(d(0.35, 0.6), j(above, 0.08), j(mirror(above), 0.08))
            sync()
        R.hold(d(0.05, 0.25))
        L.hold(R.t - L.t)
    elif sign == "Dress":
        c = (-1.3, -1.4, -3.0)
        chest, low, out = place((-0.55, -1.6, -1.7), c), place((-0.95, -1.35, -3.65), c), place((-2.3, -1.0, -3.7), c)
        both(d(0.5, 0.8), chest, j(mirror(chest), 0.05))
        sync()
        R.hold(d(0.05, 0.25))
        L.hold(R.t - L.t)
        both(d(0.55, 0.9), low, j(mirror(low), 0.06))
        both(d(0.35, 0.6), out, j(mirror(out), 0.06))
        sync()
        R.hold(d(0.1, 0.4))
        L.hold(R.t - L.t)
    elif sign == "Eat":
        c = (-0.1, -1.65, -1.6)
        bowl_l = place((0.4, -1.75, -1.95), c)
        low_r, mouth_r = place((0.0, -1.8, -1.95), c), place((-0.3, -1.65, -1.35), c)
        both(d(0.5, 0.85), mouth_r, j((0.45, -1.7, -1.55), 0.06))   # both hands towards the mouth
        L.move(d(0.25, 0.45), bowl_l)
        for _ in range(rng.choice((2, 3, 3, 4))):
            half = d(0.22, 0.38)
            R.move(half, j(low_r, 0.06))
            R.move(half, j(mouth_r, 0.05))
            L.wait_until(R.t - rng.uniform(0.0, 0.2))
            L.move(0.15, j(bowl_l, 0.05))
        sync()
    elif sign in ("Left", "Right", "Wide", "Light"):
        if sign == "Light":
            c = (-1.3, -0.9, 0.3)
            up = place((-1.35, -0.9, 0.85), c)
            R.move(d(0.55, 0.9), up, via=[j((-1.6, -1.3, -1.0), 0.1)])
            for _ in range(rng.choice((0, 1, 1, 2))):
                R.move(d(0.15, 0.25), j(up, 0.12))
            R.hold(d(0.4, 1.1))
        else:
            c = (-2.0, -1.0, -1.8)
            out = place((-2.75, -0.75, -1.25), c)
            if sign == "Left":
                L.move(d(0.55, 0.9), mirror(out), via=[j(mirror((-2.0, -1.2, -2.6)), 0.1)])
                for _ in range(rng.choice((0, 0, 1))):
                    L.move(d(0.15, 0.3), j(mirror(out), 0.1))
                L.hold(d(0.4, 1.1))
            elif sign == "Right":
                R.move(d(0.55, 0.9), out, via=[j((-2.0, -1.2, -2.6), 0.1)])
                for _ in range(rng.choice((0, 0, 1))):
                    R.move(d(0.15, 0.3), j(out, 0.1))
                R.hold(d(0.4, 1.1))
            else:
                dur = d(0.55, 0.9)
                both(dur, out, j(mirror(out), 0.1), via_r=[j((-2.0, -1.2, -2.6), 0.1)],
                     via_l=[j(mirror((-2.0, -1.2, -2.6)), 0.1)])
                sync()
                R.hold(d(0.4, 1.1))
                L.hold(R.t - L.t)
    elif sign == "Love":
        c = (0.0, -1.6, -1.8)
        r_on_l, l_on_r = place((0.68, -1.55, -1.7), c), place((-0.68, -1.72, -1.85), c)
        R.move(d(0.55, 0.9), r_on_l, via=[j((-0.6, -1.7, -2.6), 0.1)])
        L.move(d(0.55, 0.9) + abs(lag), l_on_r, via=[j((0.6, -1.8, -2.7), 0.1)])
        sync()
        for _ in range(rng.choice((0, 1, 2))):   # a small hug
            both(d(0.25, 0.4), j(_add(r_on_l, (0.15, 0.15, 0.0)), 0.03), j(_add(l_on_r, (-0.15, 0.15, 0.0)), 0.03))
            both(d(0.25, 0.4), j(r_on_l, 0.03), j(l_on_r, 0.03))
        R.hold(d(0.4, 1.0))
        L.hold(R.t - L.t)
    elif sign == "Run":
        c = (-1.5, -1.25, -2.45)
        fwd, back = place((-1.45, -1.7, -2.0), c), place((-1.6, -0.8, -2.85), c)
        both(d(0.45, 0.75), back, j(mirror(fwd), 0.05))
        sync()
        for k in range(rng.choice((3, 4, 5, 6))):
            half = d(0.2, 0.32)
            if k % 2 == 0:
                both(half, j(fwd, 0.06), j(mirror(back), 0.06))
            else:
                both(half, j(back, 0.06), j(mirror(fwd), 0.06))
            sync()
    elif sign == "We":
        c = (-0.2, -1.45, -1.7)
        left_chest, r_shoulder = place((0.75, -1.5, -2.0), c), place((-1.3, -1.3, -1.25), c)
        R.move(d(0.5, 0.85), left_chest)
        R.hold(d(0.05, 0.2))
        R.move(d(0.5, 0.85), r_shoulder, via=[j((-0.25, -1.72, -1.7), 0.06)])
        R.hold(d(0.15, 0.5))
    elif sign == "Why":
        c = (0.7, -1.3, -1.9)
        off, on = place((0.72, -1.6, -1.9), c), place((0.72, -1.1, -1.95), c)
        R.move(d(0.5, 0.85), off)
        for _ in range(2):
            half = d(0.15, 0.25)
            R.move(half, j(on, 0.04))
            R.move(half, j(off, 0.04))
        R.hold(d(0.1, 0.35))
    elif sign == ONE_HAND:
        _signing_motion(R, L, rng, d, one_hand=True)
        sync()
    elif sign == FREE and look == "real":
        _signing_motion(R, L, rng, d)
        sync()
    elif sign == FREE:
        _free_motion(R, rng, d, side=-1.0)
        _free_motion(L, rng, d, side=1.0)
        sync()
    # back to rest; the idle hand of a one-handed sign drifts there all along
    sync()
    R.move(d(0.45, 0.85), j(rest_r, 0.06))
    L.move(d(0.45, 0.85), j(rest_l, 0.06))
    sync()
    tail = d(0.15, 0.7) * speed
    R.hold(tail)
    L.hold(tail)
    drift = rng.uniform(0.04, 0.12)
    params = {"speed": round(speed, 3), "amplitude": round(amp, 3), "shift": [round(v, 3) for v in shift],
              "drift": round(drift, 3), "rest_right": [round(v, 3) for v in rest_r]}
    return Performance(sign, R, L, R.t, _Noise(rng, drift), _Noise(rng, drift), params)


def _free_motion(path, rng, d, side):
    """Random waypoints over the reachable pose space of one hand (side -1: right), avoiding the face."""
    shoulder = (SHOULDER_R[0] * -side, SHOULDER_R[1], SHOULDER_R[2]) if side > 0 else SHOULDER_R
    target_time = rng.uniform(4.0, 7.5)
    while path.t < target_time:
        for _ in range(100):
            p = (side * rng.uniform(-1.0, 3.0), rng.uniform(-2.1, -0.8), rng.uniform(-3.9, 1.0))
            dist = math.dist(p, shoulder)
            if dist > REACH * 0.97 or dist < 1.2:
                continue
            seg = [tuple(path.pos[i] + (p[i] - path.pos[i]) * k / 6.0 for i in range(3)) for k in range(7)]
            if any(_near_face(q) for q in seg):
                continue
            break
        else:
            p = path.pos
        path.move(d(0.35, 1.1), p)
        if rng.random() < 0.3:
            path.hold(d(0.1, 0.5))


def _reachable(p, side):
    shoulder = (SHOULDER_R[0] * -side, SHOULDER_R[1], SHOULDER_R[2])
    return 1.0 < math.dist(p, shoulder) < REACH * 0.97


def _clear_of_face(a, b):
    return not any(_near_face(tuple(a[i] + (b[i] - a[i]) * k / 6.0 for i in range(3))) for k in range(7))


def _signing_motion(R, L, rng, d, one_hand=False):
    """Both hands moving as real signing mostly does (public sign-language clips, in face units): in
    the signing space in front of the chest, often together near the midline, one hand up beside the
    face or chin now and then, and short spells at rest; moves of 0.25-0.8 s with holds. one_hand:
    the right hand signs alone (in the signing space, beside the face, at the midline) while the left
    stays near its rest pose, as in much one-handed signing (mirrored training covers the left hand)."""
    target_time = R.t + rng.uniform(4.0, 7.5)
    left_rest = L.pos
    while R.t < target_time:
        for _ in range(100):
            mode = rng.random()
            if one_hand:
                pl = (left_rest[0] + rng.gauss(0, 0.08), left_rest[1] + rng.gauss(0, 0.05), left_rest[2] + rng.gauss(0, 0.08))
                if mode < 0.55:
                    pr = (-rng.uniform(-0.5, 2.4), rng.uniform(-2.0, -0.9), rng.uniform(-3.3, -0.6))
                elif mode < 0.8:
                    pr = (-rng.uniform(1.05, 1.6), rng.uniform(-1.2, -0.6), rng.uniform(-1.3, 0.4))
                else:
                    pr = (rng.uniform(-0.6, 0.6), rng.uniform(-1.9, -1.1), rng.uniform(-2.9, -1.3))
            elif mode < 0.35:     # together in front of the chest
                c = (rng.uniform(-0.7, 0.7), rng.uniform(-1.9, -1.1), rng.uniform(-2.9, -1.3))
                gap = rng.uniform(0.25, 0.8)
                pr = (c[0] - gap, c[1] + rng.gauss(0, 0.1), c[2] + rng.gauss(0, 0.2))
                pl = (c[0] + gap, c[1] + rng.gauss(0, 0.1), c[2] + rng.gauss(0, 0.2))
            elif mode < 0.75:   # apart, each hand anywhere in the signing space
                pr = (-rng.uniform(-0.5, 2.4), rng.uniform(-2.0, -0.9), rng.uniform(-3.3, -0.6))
                pl = (rng.uniform(-0.5, 2.4), rng.uniform(-2.0, -0.9), rng.uniform(-3.3, -0.6))
            elif mode < 0.9:    # one hand up beside the face or the chin, the other lower
                up = (rng.uniform(1.05, 1.6), rng.uniform(-1.2, -0.6), rng.uniform(-1.3, 0.4))
                low = (rng.uniform(0.3, 1.8), rng.uniform(-1.8, -1.0), rng.uniform(-3.4, -1.8))
                if rng.random() < 0.6:
                    pr, pl = mirror(up), low
                else:
                    pr, pl = mirror(low), up
            else:               # at rest, low (below a tight frame's bottom edge)
                pr = (REST_R[0] + rng.gauss(0, 0.2), REST_R[1] + rng.gauss(0, 0.1), REST_R[2] + rng.gauss(0, 0.2))
                pl = (-REST_R[0] + rng.gauss(0, 0.2), REST_R[1] + rng.gauss(0, 0.1), REST_R[2] + rng.gauss(0, 0.2))
            if (_reachable(pr, -1.0) and _reachable(pl, 1.0) and _clear_of_face(R.pos, pr)
                    and _clear_of_face(L.pos, pl)):
                break
        else:
            pr, pl = R.pos, L.pos
        dur = d(0.25, 0.8)
        R.move(dur, pr)
        L.move(dur * rng.uniform(0.9, 1.1), pl)
        L.wait_until(R.t)
        R.wait_until(L.t)
        if rng.random() < 0.35:
            hold = d(0.1, 0.6)
            R.hold(hold)
            L.hold(hold)


def natural_frames(perf, fps, rng):
    """A clip length in frames for a performance at fps: its duration plus some rest (up to 60 % more),
    kept inside the thesis's range (51 to 161 frames at 15 frames/s; the same durations in seconds at
    other rates)."""
    lo = int(round(MIN_FRAMES_15 * fps / 15.0))
    hi = int(round(MAX_FRAMES_15 * fps / 15.0))
    n = int(round(perf.duration * fps * rng.uniform(1.0, 1.6)))
    return max(lo, min(hi, n))
