"""YUV4MPEG2 (.y4m) writing, the layout native/src/video.cpp reads and sasl::Y4mWriter writes: C444
as full-range YCbCr (OpenCV's COLOR_BGR2YCrCb, planes Y, Cb, Cr) or C420jpeg (OpenCV's I420)."""


def header(width, height, rate, c420=False):
    """The stream header; rate: the frame rate as 'num:den'."""
    return ("YUV4MPEG2 W%d H%d F%s Ip A1:1 %s\n" % (width, height, rate, "C420jpeg" if c420 else "C444")).encode("ascii")


def frame_planes(img, c420=False):
    """One BGR frame's planes as bytes, in file order."""
    import cv2
    if c420:
        return [cv2.cvtColor(img, cv2.COLOR_BGR2YUV_I420).tobytes()]  # Y, U, V planes
    y, cr, cb = cv2.split(cv2.cvtColor(img, cv2.COLOR_BGR2YCrCb))
    return [y.tobytes(), cb.tobytes(), cr.tobytes()]


class Y4mWriter:
    """Writes a stream to an open binary file: the header now, then one FRAME per write(img)."""

    def __init__(self, f, width, height, rate, c420=False):
        self.f, self.size, self.c420 = f, (height, width), c420
        f.write(header(width, height, rate, c420))

    def write(self, img):
        if img.shape[:2] != self.size:
            raise ValueError("a frame of %dx%d in a %dx%d stream" % (img.shape[1], img.shape[0], self.size[1], self.size[0]))
        self.f.write(b"FRAME\n")
        for plane in frame_planes(img, self.c420):
            self.f.write(plane)
