"""The synthetic subjects of the signer corpus and which of them are held out.

Pure Python (no bpy, no NumPy): imported by render_sign.py inside Blender and by make_corpus.py and the
tests under /usr/bin/python3.

A subject is what stays the same for one person across their videos: skin tone (sRGB, what the
camera sees of the skin under neutral light; the face photograph is tone-shifted to it and the
avatar's skin material takes it), body size (uniform scale of the avatar), hair colour, a signing
style (how fast, how wide and how much the head moves) and a few outfits (shirt colour, sleeve
length, trouser colour), one of which each video picks from its seed, as a person wears different
clothes on different days.

Split: ``train`` subjects are for training and tuning; ``test`` subjects are held out, never used
for training or tuning (one very light and one very dark skin tone, so that the held-out accuracy
shows whether the method generalises across skin tones; the training subjects span the full range
too, from very light to the darkest).
"""

# Sleeve lengths, as the distance (metres, at body scale 1) from the shoulder joint along the arm
# where the sleeve ends; the arm is 0.55 m long to the wrist. 'none' is a sleeveless top.
SLEEVES = {"none": 0.0, "short": 0.132, "elbow": 0.27, "three_quarter": 0.40, "long": 0.50, "wrist": 0.545}

# Clothing colours (sRGB 0-255). Black and skin-like tones are included on purpose: black tops break
# hue-only skin detection (near-black pixels have arbitrary hue) and skin-coloured clothes are
# indistinguishable from skin by colour alone.
COLOURS = {
    "black": (16, 16, 18), "charcoal": (48, 50, 55), "grey": (120, 122, 126), "white": (228, 228, 224),
    "navy": (28, 36, 70), "blue": (40, 78, 150), "skyblue": (120, 165, 210), "red": (160, 28, 32),
    "maroon": (90, 24, 32), "green": (40, 110, 62), "olive": (100, 100, 50), "teal": (24, 100, 104),
    "purple": (80, 44, 110), "yellow": (220, 185, 60), "orange": (215, 110, 40), "pink": (220, 140, 160),
    # skin-like clothing
    "beige": (214, 186, 150), "tan": (180, 132, 92), "peach": (232, 176, 150), "camel": (160, 112, 70),
    "brown": (96, 62, 40), "cocoa": (70, 46, 34),
    # trousers / hair
    "denim": (50, 70, 105), "khaki": (150, 135, 100),
}

HAIR = {
    "black": (14, 12, 12), "darkbrown": (42, 28, 20), "brown": (82, 52, 32), "auburn": (110, 48, 28),
    "blonde": (190, 150, 90), "grey": (150, 148, 145),
}

# id: skin (sRGB), scale, hair, style (speed, amplitude, head motion), outfits [(shirt, sleeve, trousers)]
SUBJECTS = {
    "s01": {"skin": (240, 208, 192), "tone": "very light", "scale": 0.94, "hair": "blonde",
            "style": {"speed": 1.05, "amplitude": 0.95, "head": 1.0}, "split": "train",
            "outfits": [("black", "long", "denim"), ("red", "short", "charcoal"), ("beige", "three_quarter", "khaki")]},
    "s02": {"skin": (230, 190, 166), "tone": "light", "scale": 1.04, "hair": "auburn",
            "style": {"speed": 0.95, "amplitude": 1.05, "head": 0.8}, "split": "test",
            "outfits": [("navy", "short", "denim"), ("peach", "long", "black"), ("white", "none", "khaki")]},
    "s03": {"skin": (218, 172, 140), "tone": "light-medium", "scale": 1.10, "hair": "brown",
            "style": {"speed": 0.9, "amplitude": 1.1, "head": 1.2}, "split": "train",
            "outfits": [("green", "short", "denim"), ("tan", "elbow", "charcoal"), ("black", "none", "black")]},
    "s04": {"skin": (204, 160, 118), "tone": "olive", "scale": 0.90, "hair": "black",
            "style": {"speed": 1.15, "amplitude": 0.9, "head": 0.7}, "split": "train",
            "outfits": [("white", "long", "black"), ("teal", "short", "khaki"), ("camel", "three_quarter", "denim")]},
    "s05": {"skin": (186, 134, 98), "tone": "medium", "scale": 1.00, "hair": "darkbrown",
            "style": {"speed": 1.0, "amplitude": 1.0, "head": 1.0}, "split": "train",
            "outfits": [("blue", "short", "denim"), ("black", "long", "charcoal"), ("yellow", "none", "khaki")]},
    "s06": {"skin": (162, 112, 78), "tone": "tan", "scale": 1.07, "hair": "black",
            "style": {"speed": 0.85, "amplitude": 1.08, "head": 1.3}, "split": "train",
            "outfits": [("maroon", "elbow", "black"), ("skyblue", "short", "denim"), ("beige", "long", "charcoal")]},
    "s07": {"skin": (134, 90, 62), "tone": "brown", "scale": 0.96, "hair": "black",
            "style": {"speed": 1.1, "amplitude": 0.95, "head": 0.9}, "split": "train",
            "outfits": [("orange", "short", "charcoal"), ("charcoal", "long", "black"), ("camel", "none", "denim")]},
    "s08": {"skin": (106, 70, 50), "tone": "dark brown", "scale": 1.12, "hair": "black",
            "style": {"speed": 0.95, "amplitude": 1.12, "head": 1.1}, "split": "train",
            "outfits": [("white", "short", "denim"), ("purple", "three_quarter", "black"), ("brown", "long", "khaki")]},
    "s09": {"skin": (76, 50, 38), "tone": "very dark", "scale": 0.92, "hair": "black",
            "style": {"speed": 1.05, "amplitude": 0.92, "head": 1.0}, "split": "test",
            "outfits": [("pink", "short", "denim"), ("black", "long", "charcoal"), ("cocoa", "elbow", "khaki")]},
    "s10": {"skin": (56, 38, 30), "tone": "deepest", "scale": 1.02, "hair": "grey",
            "style": {"speed": 0.92, "amplitude": 1.0, "head": 0.8}, "split": "train",
            "outfits": [("yellow", "short", "black"), ("cocoa", "long", "denim"), ("skyblue", "none", "charcoal")]},
    # Training subjects s11-s16: held-out accuracy grows with every subject the model sees.
    "s11": {"skin": (236, 200, 178), "tone": "very light", "scale": 1.08, "hair": "darkbrown",
            "style": {"speed": 1.12, "amplitude": 1.06, "head": 0.9}, "split": "train",
            "outfits": [("charcoal", "three_quarter", "denim"), ("pink", "short", "khaki"), ("peach", "none", "black")]},
    "s12": {"skin": (210, 164, 128), "tone": "light-medium", "scale": 0.88, "hair": "black",
            "style": {"speed": 0.88, "amplitude": 0.94, "head": 1.2}, "split": "train",
            "outfits": [("red", "long", "black"), ("beige", "short", "denim"), ("navy", "elbow", "khaki")]},
    "s13": {"skin": (176, 124, 88), "tone": "medium", "scale": 1.14, "hair": "brown",
            "style": {"speed": 1.0, "amplitude": 1.1, "head": 0.7}, "split": "train",
            "outfits": [("olive", "short", "charcoal"), ("tan", "long", "black"), ("white", "three_quarter", "denim")]},
    "s14": {"skin": (146, 100, 70), "tone": "brown", "scale": 0.98, "hair": "black",
            "style": {"speed": 1.08, "amplitude": 0.9, "head": 1.1}, "split": "train",
            "outfits": [("black", "short", "khaki"), ("green", "long", "denim"), ("camel", "elbow", "charcoal")]},
    "s15": {"skin": (92, 60, 44), "tone": "dark brown", "scale": 1.05, "hair": "black",
            "style": {"speed": 0.94, "amplitude": 1.04, "head": 0.9}, "split": "train",
            "outfits": [("grey", "short", "black"), ("brown", "three_quarter", "denim"), ("orange", "long", "khaki")]},
    "s16": {"skin": (66, 44, 34), "tone": "very dark", "scale": 0.95, "hair": "darkbrown",
            "style": {"speed": 1.02, "amplitude": 0.98, "head": 1.2}, "split": "train",
            "outfits": [("white", "long", "charcoal"), ("cocoa", "short", "black"), ("purple", "none", "denim")]},
    # Training subjects s17-s24.
    "s17": {"skin": (244, 214, 196), "tone": "very light", "scale": 0.91, "hair": "auburn",
            "style": {"speed": 0.97, "amplitude": 1.12, "head": 1.1}, "split": "train",
            "outfits": [("teal", "long", "khaki"), ("black", "elbow", "denim"), ("beige", "short", "charcoal")]},
    "s18": {"skin": (224, 182, 150), "tone": "light", "scale": 1.11, "hair": "blonde",
            "style": {"speed": 1.08, "amplitude": 0.97, "head": 0.8}, "split": "train",
            "outfits": [("maroon", "short", "black"), ("skyblue", "long", "khaki"), ("tan", "none", "denim")]},
    "s19": {"skin": (196, 150, 110), "tone": "olive", "scale": 1.00, "hair": "black",
            "style": {"speed": 0.9, "amplitude": 1.02, "head": 1.3}, "split": "train",
            "outfits": [("yellow", "elbow", "charcoal"), ("navy", "three_quarter", "denim"), ("peach", "short", "black")]},
    "s20": {"skin": (170, 118, 84), "tone": "medium", "scale": 0.93, "hair": "darkbrown",
            "style": {"speed": 1.14, "amplitude": 1.08, "head": 1.0}, "split": "train",
            "outfits": [("purple", "short", "khaki"), ("camel", "long", "black"), ("grey", "none", "denim")]},
    "s21": {"skin": (152, 104, 72), "tone": "tan", "scale": 1.09, "hair": "black",
            "style": {"speed": 0.86, "amplitude": 0.93, "head": 0.9}, "split": "train",
            "outfits": [("red", "three_quarter", "denim"), ("white", "short", "charcoal"), ("brown", "elbow", "black")]},
    "s22": {"skin": (120, 80, 56), "tone": "brown", "scale": 1.03, "hair": "grey",
            "style": {"speed": 1.03, "amplitude": 1.14, "head": 1.2}, "split": "train",
            "outfits": [("green", "none", "black"), ("orange", "short", "denim"), ("charcoal", "long", "khaki")]},
    "s23": {"skin": (84, 56, 40), "tone": "dark brown", "scale": 0.97, "hair": "black",
            "style": {"speed": 0.99, "amplitude": 0.9, "head": 0.7}, "split": "train",
            "outfits": [("blue", "long", "charcoal"), ("pink", "elbow", "black"), ("cocoa", "short", "khaki")]},
    "s24": {"skin": (60, 40, 31), "tone": "deepest", "scale": 1.06, "hair": "darkbrown",
            "style": {"speed": 1.1, "amplitude": 1.0, "head": 1.0}, "split": "train",
            "outfits": [("olive", "long", "denim"), ("yellow", "short", "charcoal"), ("black", "three_quarter", "black")]},
    # Training subjects s25-s32, rendered keeping every third frame (make_corpus.py --keep-every 3).
    "s25": {"skin": (238, 204, 184), "tone": "very light", "scale": 1.01, "hair": "brown",
            "style": {"speed": 0.93, "amplitude": 1.0, "head": 1.25}, "split": "train",
            "outfits": [("navy", "long", "khaki"), ("peach", "elbow", "charcoal"), ("green", "short", "black")]},
    "s26": {"skin": (216, 176, 146), "tone": "light", "scale": 0.89, "hair": "black",
            "style": {"speed": 1.1, "amplitude": 1.07, "head": 0.85}, "split": "train",
            "outfits": [("charcoal", "short", "denim"), ("pink", "long", "black"), ("camel", "three_quarter", "khaki")]},
    "s27": {"skin": (200, 156, 120), "tone": "olive", "scale": 1.13, "hair": "darkbrown",
            "style": {"speed": 0.87, "amplitude": 0.96, "head": 1.05}, "split": "train",
            "outfits": [("white", "elbow", "denim"), ("black", "short", "khaki"), ("tan", "long", "charcoal")]},
    "s28": {"skin": (180, 128, 92), "tone": "medium", "scale": 0.97, "hair": "black",
            "style": {"speed": 1.06, "amplitude": 1.13, "head": 0.75}, "split": "train",
            "outfits": [("teal", "three_quarter", "black"), ("beige", "short", "denim"), ("maroon", "long", "khaki")]},
    "s29": {"skin": (158, 108, 76), "tone": "tan", "scale": 1.04, "hair": "grey",
            "style": {"speed": 0.96, "amplitude": 0.91, "head": 1.15}, "split": "train",
            "outfits": [("skyblue", "short", "charcoal"), ("brown", "none", "denim"), ("purple", "long", "black")]},
    "s30": {"skin": (128, 86, 60), "tone": "brown", "scale": 0.92, "hair": "black",
            "style": {"speed": 1.13, "amplitude": 1.02, "head": 0.95}, "split": "train",
            "outfits": [("yellow", "long", "black"), ("cocoa", "three_quarter", "khaki"), ("blue", "short", "denim")]},
    "s31": {"skin": (98, 64, 46), "tone": "dark brown", "scale": 1.1, "hair": "darkbrown",
            "style": {"speed": 0.9, "amplitude": 1.09, "head": 1.0}, "split": "train",
            "outfits": [("red", "short", "khaki"), ("grey", "long", "charcoal"), ("orange", "elbow", "black")]},
    "s32": {"skin": (70, 46, 35), "tone": "very dark", "scale": 0.99, "hair": "black",
            "style": {"speed": 1.0, "amplitude": 0.97, "head": 1.1}, "split": "train",
            "outfits": [("white", "short", "black"), ("olive", "long", "denim"), ("camel", "none", "charcoal")]},
    # Training subjects s33-s40, a little wider in signing style than s01-s32.
    "s33": {"skin": (242, 210, 188), "tone": "very light", "scale": 1.12, "hair": "grey",
            "style": {"speed": 1.17, "amplitude": 0.88, "head": 1.0}, "split": "train",
            "outfits": [("green", "long", "black"), ("tan", "short", "denim"), ("navy", "none", "khaki")]},
    "s34": {"skin": (226, 186, 158), "tone": "light", "scale": 0.95, "hair": "darkbrown",
            "style": {"speed": 0.83, "amplitude": 1.15, "head": 1.3}, "split": "train",
            "outfits": [("orange", "three_quarter", "charcoal"), ("black", "short", "khaki"), ("beige", "long", "denim")]},
    "s35": {"skin": (208, 166, 132), "tone": "light-medium", "scale": 1.06, "hair": "auburn",
            "style": {"speed": 1.04, "amplitude": 0.87, "head": 0.7}, "split": "train",
            "outfits": [("blue", "elbow", "black"), ("camel", "short", "charcoal"), ("white", "long", "khaki")]},
    "s36": {"skin": (188, 140, 104), "tone": "medium", "scale": 0.9, "hair": "black",
            "style": {"speed": 0.91, "amplitude": 1.05, "head": 1.15}, "split": "train",
            "outfits": [("pink", "long", "denim"), ("charcoal", "none", "black"), ("peach", "short", "khaki")]},
    "s37": {"skin": (164, 114, 82), "tone": "tan", "scale": 1.0, "hair": "brown",
            "style": {"speed": 1.12, "amplitude": 1.1, "head": 0.9}, "split": "train",
            "outfits": [("maroon", "long", "khaki"), ("yellow", "elbow", "denim"), ("cocoa", "short", "black")]},
    "s38": {"skin": (138, 94, 66), "tone": "brown", "scale": 1.09, "hair": "black",
            "style": {"speed": 0.88, "amplitude": 0.92, "head": 1.25}, "split": "train",
            "outfits": [("skyblue", "three_quarter", "black"), ("brown", "short", "charcoal"), ("red", "none", "denim")]},
    "s39": {"skin": (102, 68, 48), "tone": "dark brown", "scale": 0.93, "hair": "black",
            "style": {"speed": 1.07, "amplitude": 1.16, "head": 0.8}, "split": "train",
            "outfits": [("teal", "short", "denim"), ("beige", "long", "black"), ("grey", "elbow", "khaki")]},
    "s40": {"skin": (62, 42, 32), "tone": "deepest", "scale": 1.04, "hair": "darkbrown",
            "style": {"speed": 0.95, "amplitude": 0.9, "head": 1.05}, "split": "train",
            "outfits": [("purple", "long", "charcoal"), ("white", "three_quarter", "denim"), ("olive", "short", "black")]},
}


def subject_ids(split=None):
    """Subject ids in order; split 'train' or 'test' (held out) narrows the list."""
    if split not in (None, "train", "test"):
        raise ValueError(f"unknown split {split!r} (train, test)")
    return [s for s, d in SUBJECTS.items() if split is None or d["split"] == split]


def get(subject):
    if subject not in SUBJECTS:
        raise KeyError(f"unknown subject {subject!r} (known: {', '.join(SUBJECTS)})")
    return SUBJECTS[subject]


def held_out():
    return subject_ids("test")
