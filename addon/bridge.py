"""The one place where Python touches the compiled module (sasl._core), as Cycles' bridge does.

The module is looked for, in order: next to this add-on (the installed zip ships it in
``native/``), in $SASL_NATIVE_PATH, and in the source tree's ``build/python`` (development).
Everything else in the add-on calls the functions here and sees plain Python and NumPy values.
"""
import gzip
import importlib
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE_ROOT = os.path.dirname(HERE)  # the repository root when running from the source tree

_module = None
_import_error = None
_module_dir = None


class NativeError(Exception):
    """A problem the user can act on (bad video, bad model, missing module): shown with self.report."""


class Cancelled(Exception):
    pass


def _candidate_dirs():
    yield os.path.join(HERE, "native")
    env = os.environ.get("SASL_NATIVE_PATH")
    if env:
        yield env
    yield os.path.join(SOURCE_ROOT, "build", "python")


def native():
    """The compiled module, imported on first use; raises NativeError if it cannot be found."""
    global _module, _import_error, _module_dir
    if _module is not None:
        return _module
    errors = []
    for d in _candidate_dirs():
        if not os.path.isdir(os.path.join(d, "sasl")):
            continue
        sys.path.insert(0, d)
        try:
            _module = importlib.import_module("sasl")
            _module_dir = d
            return _module
        except ImportError as e:  # e.g. built for another Python
            errors.append(f"{d}: {e}")
            sys.modules.pop("sasl", None)
        finally:
            sys.path.remove(d)
    _import_error = "; ".join(errors) or "not found in " + ", ".join(_candidate_dirs())
    raise NativeError("the native module sasl._core is missing (" + _import_error + "); build it with "
                      "`python3 build_addon.py` or install the add-on zip")


_status = None
_backends = None


def status():
    """(ok, text) for the preferences and the panel; asked once (panels redraw often and device
    discovery is not free)."""
    global _status
    if _status is None or not _status[0]:
        try:
            m = native()
        except NativeError as e:
            return False, str(e)
        devices = ", ".join(d["name"] for d in m.cuda_devices()) or "none"
        _status = (True, f"sasl {m.__version__} from {_module_dir}; backends {', '.join(available_backends())}; "
                         f"CUDA devices: {devices}")
    return _status


def available_backends():
    global _backends
    if _backends is None:
        try:
            _backends = list(native().available_backends())
        except NativeError:
            return ["cpu"]
    return _backends


def cuda_device_names():
    """The CUDA devices the module found (none without a driver or a device, or in a CPU-only build)."""
    try:
        return [d["name"] for d in native().cuda_devices()]
    except NativeError:
        return []


def cuda_missing_reason():
    """Why CUDA cannot be used here, in words (the module reports it through its capabilities)."""
    try:
        m = native()
    except NativeError as e:
        return str(e)
    if hasattr(m, "cuda_built") and not m.cuda_built():
        return "this build of the native module has no CUDA support"
    return "no CUDA device found" if not m.cuda_devices() else "CUDA device present"


def param_table():
    return list(native().param_table())


def decoder_param_table():
    """The temporal decoder's parameters (native/src/decoder.cpp), as param_table gives them."""
    return native().decoder_param_table()


def decoder_defaults():
    return native().decoder_defaults()


def check_decoder(values):
    """Decoder parameter values checked by the core (names, ranges); all of them, defaults filled in."""
    m = native()
    try:
        return m.decoder_params(dict(values))
    except m.Error as e:
        raise NativeError(str(e)) from None


def preset_params(preset):
    return dict(native().preset_params(preset))


def default_model_path():
    for p in (os.path.join(HERE, "data", "default.saslmodel"), os.path.join(SOURCE_ROOT, "models", "default.saslmodel")):
        if os.path.isfile(p):
            return p
    return ""


def bundled_cascade():
    """The cascade shipped in the zip, used when OpenCV's own data folder is absent."""
    p = os.path.join(HERE, "data", "haarcascade_frontalface_alt2.xml")
    return p if os.path.isfile(p) else ""


_model_cache = {}


def load_model(path):
    if not path:
        raise NativeError("no model chosen (set one in the panel or the add-on preferences)")
    if not os.path.isfile(path):
        raise NativeError(f"model '{path}' not found")
    key = (os.path.abspath(path), os.path.getmtime(path))
    if key not in _model_cache:
        m = native()
        try:
            _model_cache.clear()
            _model_cache[key] = m.Model.load(path)
        except m.Error as e:
            raise NativeError(str(e)) from None
    return _model_cache[key]


def model_params(path):
    return dict(load_model(path).params)


def model_header_params(path):
    """The extraction parameters a model file was trained with, read from its header alone: loading
    the whole model (its support vectors) takes seconds, too long for registering the add-on or
    choosing a file. The native loader stays the judge of a model's validity (load_model)."""
    if not path or not os.path.isfile(path):
        raise NativeError(f"model '{path}' not found")
    try:
        with open(path, "rb") as raw:
            gzipped = raw.read(2) == b"\x1f\x8b"
        with (gzip.open(path, "rt", encoding="utf-8") if gzipped else open(path, encoding="utf-8")) as f:
            if not f.readline().startswith("SASLMODEL "):
                raise NativeError(f"'{path}' is not a sasl model")
            params = {}
            for line in f:
                if line.startswith("extraction.") and "=" in line:
                    name, value = line[len("extraction."):].rstrip("\n").split("=", 1)
                    params[name] = value
                elif line.startswith("preset="):  # the preset it was extracted under, as Model.params gives it
                    params["preset"] = line[len("preset="):].rstrip("\n")
                elif line.startswith(("right_svm", "left_svm")):
                    break
    except (OSError, UnicodeDecodeError, EOFError) as e:
        raise NativeError(f"model '{path}' cannot be read: {e}") from None
    # A parameter the file does not name keeps its preset's default, as the native loader reads it.
    try:
        m = native()
    except NativeError:  # no module: the header alone
        return params
    try:
        full = dict(m.preset_params(params.get("preset", "default")))
    except m.Error:  # an unknown preset: the native loader will say so
        return params
    full.update(params)
    return full


def _with_cascade(params):
    params = dict(params)
    if not params.get("cascade") and bundled_cascade() and not os.path.isfile(
            "/usr/share/opencv4/haarcascades/haarcascade_frontalface_alt2.xml"):
        params["cascade"] = bundled_cascade()
    return params


def analyse(video, model_path, params, preset="", backend="cpu", progress=None, csv_out="", decoder=None):
    """Runs the native pipeline; returns the module's dict of NumPy arrays. Thread-safe: called
    from the modal operator's worker thread with the GIL released inside. decoder: the temporal
    decoder's parameter values ({"decoder": "viterbi", ...}; None: the SVMs' own cells)."""
    m = native()
    if not video:
        raise NativeError("no video chosen")
    if not os.path.isfile(video):
        raise NativeError(f"video '{video}' not found")
    model = load_model(model_path)
    try:
        return m.analyse(video, model, preset=preset, params=_with_cascade(params), backend=backend, progress=progress,
                         csv_out=csv_out, decoder=dict(decoder or {}))
    except m.Cancelled:
        raise Cancelled() from None
    except m.Error as e:
        raise NativeError(str(e)) from None


def open_live(source, model_path, params, preset="", backend="cpu", realtime=True):
    """Live analysis running (the module's LiveSession) over a camera index ("0"), a stream URL or
    a video file played at its own rate. Its latest(), latest_image(), take_results(), stats() and
    stop() do not wait on the analysis."""
    m = native()
    if not source:
        raise NativeError("no live source chosen (a camera number such as 0, a stream URL or a video file)")
    model = load_model(model_path)
    try:
        return m.LiveSession(source, model, preset=preset, params=_with_cascade(params), backend=backend,
                             realtime=realtime)
    except m.Error as e:
        raise NativeError(str(e)) from None


def steady_seconds():
    """The clock of a live result's capture_time."""
    return native().steady_seconds()


def analyse_batch(videos, model_path, params, preset="", devices="cpu", jobs=1, csv_out=(), done=None, decoder=None):
    """Analyses many videos on several workers (devices: "all", "0,1", ... or "cpu"; jobs workers per
    device). done(index, result, error, worker) runs on this thread once per video, in input order
    (result None and error a message for a video that failed); returning False stops the batch."""
    m = native()
    model = load_model(model_path)
    try:
        m.analyse_batch(list(videos), model, preset=preset, params=_with_cascade(params), devices=devices, jobs=jobs,
                        csv_out=list(csv_out), done=done, decoder=dict(decoder or {}))
    except m.Error as e:
        raise NativeError(str(e)) from None


def frame_features(video, model_path, params, preset="", backend="cpu", progress=None):
    """Every frame's 40x30 feature image (None where a frame was not processed) and the per-frame
    face boxes, from one extraction of the video with the model's settings: what a signer model is
    built from. Thread-safe like analyse()."""
    m = native()
    if not video or not os.path.isfile(video):
        raise NativeError(f"video '{video}' not found" if video else "no video chosen")
    model = load_model(model_path)
    try:
        r = m.analyse(video, None, preset=preset, params=_with_cascade(params), backend=backend, progress=progress,
                      with_features=True)
    except m.Cancelled:
        raise Cancelled() from None
    except m.Error as e:
        raise NativeError(str(e)) from None
    if model.cell_count != 168:
        raise NativeError("the model's grid is not the 14x12 grid the add-on maps")
    return r


def calibrated_model(base_path, features, right_cells, left_cells, out_path, info=""):
    """Builds the signer model (the base model with the corrected frames as exemplars) and saves it
    to out_path, compressed and atomically. Thread-safe."""
    m = native()
    if not os.path.isfile(base_path):
        raise NativeError(f"model '{base_path}' not found")
    try:
        model = m.Model.calibrated(base_path, features, right_cells, left_cells, info)
        model.save(out_path, True)
    except m.Error as e:
        raise NativeError(str(e)) from None
    return out_path


def stage_images(video, frame, params, preset="", model_path="", backend="cpu"):
    m = native()
    if not video or not os.path.isfile(video):
        raise NativeError(f"video '{video}' not found" if video else "no video chosen")
    model = load_model(model_path) if model_path else None
    try:
        return m.stage_images(video, frame, preset=preset, params=_with_cascade(params), model=model, backend=backend)
    except m.Error as e:
        raise NativeError(str(e)) from None


def cell_centre(cell, face):
    return native().cell_centre(cell, face)
