"""The background analysis behind the modal *Analyse and animate*: the native pipeline runs on a
worker thread (it releases the GIL), the main thread polls the job from the operator's timer and
applies the result itself (bpy is only touched from the main thread). No UI here: the operator
reports; tests drive a job directly, since background Blender runs no event loop for a modal
operator."""
import threading

from .. import bridge

# Cancelled jobs whose worker thread may still be ending (at its next progress check): their
# results are dropped, and unregistering waits for them.
_abandoned = []


def abandon(job):
    """The operator has ended (Esc, a file load): the job's result is no longer wanted."""
    job.cancel()
    _abandoned[:] = [j for j in _abandoned if j.running()]
    if job.running():
        _abandoned.append(job)


def wait_abandoned(timeout=None):
    """Waits for the abandoned jobs' threads to end; True when none is left running."""
    for j in list(_abandoned):
        j.wait(timeout)
    _abandoned[:] = [j for j in _abandoned if j.running()]
    return not _abandoned


class AnalysisJob:
    """One analysis of inputs (video, model, params, preset, backend) on a worker thread.

    on_progress(done, total), if given, is called from the worker thread after the job's own
    bookkeeping; returning False cancels like cancel() does."""

    def __init__(self, inputs, on_progress=None):
        self.inputs = inputs
        self.done, self.total = 0, 0
        self.result, self.error = None, None
        self._cancel = False
        self._on_progress = on_progress
        self._thread = threading.Thread(target=self._work, daemon=True, name="sasl-analysis")

    def _progress(self, done, total):
        self.done, self.total = done, total
        if self._on_progress is not None and self._on_progress(done, total) is False:
            self._cancel = True
        return not self._cancel

    def _work(self):
        i = self.inputs
        try:
            self.result = bridge.analyse(i.video, i.model, i.params, i.preset, i.backend, progress=self._progress,
                                         decoder=getattr(i, "decoder", None))
        except BaseException as e:  # handed to the main thread, reported there
            self.error = e

    def start(self):
        self._thread.start()
        return self

    def cancel(self):
        self._cancel = True

    @property
    def cancelled(self):
        return self._cancel

    def running(self):
        return self._thread.is_alive()

    def wait(self, timeout=None):
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def fraction(self):
        return self.done / self.total if self.total > 0 else 0.0


class SignerJob(AnalysisJob):
    """Building a signer model (core/signer.build) on a worker thread, with the same progress, cancel
    and hand-over of the result or error as an analysis."""

    def __init__(self, inputs, build, on_progress=None):
        super().__init__(inputs, on_progress)
        self._build = build
        self._thread.name = "sasl-signer-model"

    def _work(self):
        try:
            self.result = self._build(progress=self._progress)
        except BaseException as e:  # handed to the main thread, reported there
            self.error = e
