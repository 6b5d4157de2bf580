"""Long operators that read the scene's frames, then compute on a Python thread the modal
operator polls (*Swap prop*, *Generate hands (GRIP)*): a progress bar, Esc to cancel, and
nothing in the scene changed until the result is written. Headless runs block."""
import threading

import bpy

from .operators import end_modal_job, report_failure, start_modal_job
from . import contacts

TIMER_SECONDS = 0.1
READ_SHARE = 0.2  # of the progress bar: reading frames; the rest is the computation


class Job:
    """`call(progress)` on a Python thread; `cancel()` makes its next progress call stop it."""

    def __init__(self, call):
        self.done, self.total, self.cancelled = 0, 1, False
        self.value = self.error = None
        self.thread = threading.Thread(target=self.run, args=(call,), daemon=True)
        self.thread.start()

    def run(self, call):
        try:
            self.value = call(progress=self.progress)
        except BaseException as err:  # handed to the main thread by result()
            self.error = err

    def progress(self, done, total):
        self.done, self.total = done, max(total, 1)
        return not self.cancelled

    def cancel(self):
        self.cancelled = True

    def finished(self):
        return not self.thread.is_alive()

    def result(self):
        self.thread.join()
        if self.error is not None:
            raise self.error
        return self.value


class CaptureJob:
    """Mixin for a `bpy.types.Operator`: `make_capture(context)` (a `contacts.Capture`),
    `make_call(capture)` (a call taking `progress=`), `finish(capture, result)` and
    `fail(context, err)`; `ERRORS` are the user's errors (reported), others are bugs."""
    ERRORS = (ValueError, OSError)
    job_name = "job"  # for the status bar and messages
    failure = "failed"

    def execute(self, context):
        """Blocking: headless, or when called without invoke."""
        try:
            capture = self.make_capture(context)
            try:
                capture.read(len(capture.frames))
            finally:
                capture.restore_frame()
            result = self.make_call(capture)()
        except self.ERRORS as err:
            return self.fail(context, err)
        except Exception as err:
            return report_failure(self, self.failure, err)
        return self.finish(capture, result)

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            self.capture = self.make_capture(context)
        except self.ERRORS as err:
            return self.fail(context, err)
        return start_modal_job(self, context, 1000, TIMER_SECONDS)

    def modal(self, context, event):
        if event.type == 'ESC':
            if self.job is not None:
                self.job.cancel()
            self.stop(context)
            self.report({'WARNING'}, f"{self.job_name.capitalize()} cancelled; nothing was changed")
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'RUNNING_MODAL'}  # the scene stays as read until the result is written
        try:
            return self.step(context)
        except self.ERRORS as err:
            self.stop(context)
            return self.fail(context, err)
        except Exception as err:  # a bug: still end the modal state cleanly
            self.stop(context)
            return report_failure(self, self.failure, err)

    def step(self, context):
        capture = self.capture
        if self.job is None:
            done = capture.read(contacts.FRAMES_PER_TICK)
            self.show_progress(context, "reading frames", READ_SHARE * len(capture.quaternions) / len(capture.frames))
            if done:
                capture.restore_frame()
                self.job = Job(self.make_call(capture))
            return {'RUNNING_MODAL'}
        finished = self.job.finished()  # before the progress, so the last one shown is the end
        self.show_progress(context, self.job_name, min(1.0, READ_SHARE + (1 - READ_SHARE) * self.job.done / self.job.total))
        if not finished:
            return {'RUNNING_MODAL'}
        self.stop(context)
        return self.finish(capture, self.job.result())

    def cancel(self, context):
        """Blender ends the modal state (a file load, the window closing)."""
        if self.job is not None:
            self.job.cancel()
        self.stop(context)

    def show_progress(self, context, what, fraction):
        context.window_manager.progress_update(int(1000 * fraction))
        if context.workspace is not None:
            context.workspace.status_text_set(f"hoikit {self.job_name}: {what} {100 * fraction:.0f}% (Esc cancels)")

    def stop(self, context):
        end_modal_job(self, context)
