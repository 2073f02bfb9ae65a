"""Stop signals during training: Ctrl-C, SIGTERM and SIGHUP end a run cleanly, and never mid-step.

A stop signal during :meth:`Experiment.learn <pdr_gym.agents.experiment.Experiment.learn>`
raises ``KeyboardInterrupt``, which ends SB3's ``learn``; the model is then saved as it
stands. For an off-policy algorithm (SAC, TD3) there is one place where that would save an
inconsistent run: SB3's ``collect_rollouts`` counts a step (``num_timesteps += n_envs``)
right after ``env.step`` returns, runs the callbacks (the checkpoints among them), and only
then stores the step's transitions in the replay buffer. A signal landing in between would
save a model that counts a step its buffer does not hold (and a resumed run would never
see those transitions). :class:`StepWindow` marks that stretch: it opens when the training
VecEnv's step returns and closes at the next step or at the end of the rollout (SB3 ends a
rollout after storing its last step and before it trains, :meth:`StepWindow.callback`), or at
the end of training; a signal arriving inside it is held and raised as soon as it closes. The
window spans the step's callbacks, so a signal during an evaluation on the validation
trajectories waits for the evaluation to end; never for an update. Outside the window, and for
on-policy algorithms (whose rollout buffer is not saved), a signal stops training at once.

The files written while training (checkpoints, the best model, the evaluation history) are
written with the signals held (:func:`held_signals`), the final ones with them ignored
(:func:`no_interrupt`): a signal inside a writer leaves a truncated file.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

__all__ = ["STOP_SIGNALS", "StepWindow", "held_signals", "no_interrupt", "stop_signals_interrupt"]

#: Signals that stop training cleanly (model saved, resume command printed), besides SIGINT (Ctrl-C).
STOP_SIGNALS = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None)


def _interrupt(signum: int) -> KeyboardInterrupt:
    return KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


class StepWindow(VecEnvWrapper):
    """The training VecEnv, marking the stretch from a step's return to the store of its transitions.

    While :attr:`open`, :meth:`handle` holds a stop signal instead of raising it;
    :meth:`close_window` raises the held one. Without :func:`stop_signals_interrupt` around
    training (no handler installed) the window changes nothing: the observations, rewards
    and infos are the wrapped env's, unchanged.
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.open = False
        self.held: int | None = None

    def reset(self) -> Any:
        self.close_window()
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self.close_window()  # the previous step's transitions are stored by now, whatever stored them
        self.venv.step_async(actions)

    def step_wait(self) -> Any:
        out = self.venv.step_wait()
        self.open = True  # a signal before this line raised inside the step: that step was neither counted nor stored
        return out

    def handle(self, signum: int, frame: FrameType | None) -> None:
        """The signal handler while training: hold the signal inside the window, raise it outside."""
        if self.open:
            self.held = signum
            return
        raise _interrupt(signum)

    def close_window(self) -> None:
        """Close the window; raise the signal held in it, if any."""
        self.open = False
        if self.held is not None:
            signum, self.held = self.held, None
            raise _interrupt(signum)

    def callback(self) -> BaseCallback:
        """For ``learn``'s callbacks (last): closes the window at the end of each rollout, before the update."""
        return _CloseAtRolloutEnd(self)


class _CloseAtRolloutEnd(BaseCallback):
    """SB3 ends a rollout once its steps are stored and before it trains: no signal waits through an update."""

    def __init__(self, window: StepWindow) -> None:
        super().__init__()
        self.window = window

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.window.close_window()


@contextlib.contextmanager
def stop_signals_interrupt(window: StepWindow | None = None) -> Iterator[None]:
    """While training, SIGTERM and SIGHUP stop it as Ctrl-C does (the model is saved, not lost).

    With a ``window`` (off-policy training), Ctrl-C, SIGTERM and SIGHUP go through
    :meth:`StepWindow.handle`: held while a step is counted and not yet stored. Ctrl-C keeps
    its handler where someone set another than Python's (a run started with SIGINT ignored).
    Outside the main thread nothing changes (Python handles signals there only).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def raise_now(signum: int, frame: FrameType | None) -> None:
        raise _interrupt(signum)

    handler = raise_now if window is None else window.handle
    signals = list(STOP_SIGNALS)
    if window is not None and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signals.append(signal.SIGINT)
    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        if window is not None:
            window.open = False
            window.held = None


@contextlib.contextmanager
def held_signals() -> Iterator[None]:
    """Hold Ctrl-C, SIGTERM and SIGHUP while a file is written during training, then deliver them.

    A signal raised inside ``torch.save``'s or ``np.savez``'s writer leaves a truncated file, and
    torch's writer then raises a ``RuntimeError`` over the ``KeyboardInterrupt``, so the run
    ends with an error instead of saving (what SB3's checkpoint callback does unguarded). Held
    signals go, on exit, to the handlers that were there before (the first one held: raised,
    or held further by a :class:`StepWindow`; a default action runs as it would have).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []

    def hold(signum: int, frame: FrameType | None) -> None:
        held.append(signum)

    previous = {s: signal.signal(s, hold) for s in (signal.SIGINT, *STOP_SIGNALS)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        if held:
            signum = held[0]
            handler = previous[signum]
            if callable(handler):
                handler(signum, None)
            elif handler != signal.SIG_IGN:  # SIG_DFL, or set outside Python: as if it came now
                signal.raise_signal(signum)


@contextlib.contextmanager
def no_interrupt() -> Iterator[None]:
    """Ignore Ctrl-C, SIGTERM and SIGHUP while files are written (a second signal would truncate them)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, *STOP_SIGNALS)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
