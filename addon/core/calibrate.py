"""Calibrating to one signer: which frame to correct next. Pure Python (no bpy), so that the
simulated-user evaluation (tools/calibrate_eval.py) runs the very rule the panel runs."""


def next_frame(confidence, corrected=(), first=None, last=None):
    """The frame where a correction helps most, or None when no frame is left.

    confidence: {frame: the lower of the two wrists' confidences (0..1)} of the analysed frames;
    corrected: frames already corrected; first/last: the frames to choose from (inclusive; default
    all). A frame scores (1.05 - confidence) x min(1, d / spacing): d is its distance in frames to the
    nearest corrected frame, spacing is the range's length over twice (corrected frames + 1), so the
    first choices spread over the whole range and later ones fill the gaps between them; among equal
    scores the frame furthest from the corrected ones wins, then the earliest."""
    frames = sorted(f for f in confidence if (first is None or f >= first) and (last is None or f <= last))
    done = sorted(set(corrected))
    left = [f for f in frames if f not in set(done)]
    if not left:
        return None
    span = (frames[-1] - frames[0] + 1) if frames else 1
    near = [c for c in done if (first is None or c >= first) and (last is None or c <= last)]
    spacing = max(1.0, span / (2.0 * (len(near) + 1)))
    best, best_key = None, None
    for f in left:
        d = min((abs(f - c) for c in done), default=float("inf"))
        key = ((1.05 - float(confidence[f])) * min(1.0, d / spacing), d)
        if best_key is None or key > best_key:
            best, best_key = f, key
    return best
