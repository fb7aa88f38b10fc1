"""The timeline of the viewer's panel: step and motion sliders, Play and its speed.

Play runs each motion at its real speed (× the speed setting), holds each captured view
for :data:`HOLD_S`, and goes on to the next step.
"""

from __future__ import annotations

import threading

__all__ = ["Timeline", "HOLD_S"]

HOLD_S = 0.8  # [s] Play holds each captured view this long


class Timeline:
    """Step and motion sliders, Play/Pause and speed; calls ``on_change(k, s)``.

    ``duration(k)`` [s] is how long step ``k``'s motion takes, which Play runs at its real speed.
    """

    def __init__(self, server, n_steps: int, on_change, duration, follow: bool = False):
        gui = server.gui
        self.on_change = on_change
        self.duration = duration
        self.step = gui.add_slider("step", min=0, max=max(1, n_steps - 1), step=1, initial_value=0,
                                   disabled=n_steps < 2)
        self.motion = gui.add_slider("motion [%]", min=0, max=100, step=1, initial_value=0)
        self.play = gui.add_button("Play")
        self.speed = gui.add_dropdown("speed", ("0.5x", "1x", "2x", "4x"), initial_value="1x")
        self.follow = gui.add_checkbox("follow new steps", initial_value=follow)
        self.n_steps = n_steps
        self._playing = threading.Event()
        self._stop = threading.Event()
        self._thread = None
        self.step.on_update(lambda _: self._changed())
        self.motion.on_update(lambda _: self._changed())
        self.play.on_click(lambda _: self.toggle())

    def _changed(self) -> None:
        self.on_change(int(self.step.value), float(self.motion.value) / 100.0)

    def set_steps(self, n_steps: int) -> None:
        self.n_steps = n_steps
        self.step.max = max(1, n_steps - 1)
        self.step.disabled = n_steps < 2
        if self.follow.value and n_steps:
            self.step.value = n_steps - 1
            self.motion.value = 100

    def toggle(self) -> None:
        if self._playing.is_set():
            self._playing.clear()
            self.play.label = "Play"
            return
        if int(self.step.value) >= self.n_steps - 1 and float(self.motion.value) >= 100.0:  # at the end: again
            self.step.value = 0
            self.motion.value = 0
        self._playing.set()
        self.play.label = "Pause"
        if self._thread is None or not self._thread.is_alive():
            self._thread = threading.Thread(target=self._run, name="arm-nbv-viewer-play", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        dt = 1.0 / 30.0
        held = 0.0
        while not self._stop.is_set() and self._playing.is_set():
            k, pct = int(self.step.value), float(self.motion.value)
            speed = float(self.speed.value.rstrip("x"))
            if pct >= 100.0:
                held += dt * speed
                if held >= HOLD_S:
                    held = 0.0
                    if k + 1 >= self.n_steps:
                        self._playing.clear()
                        self.play.label = "Play"
                        break
                    self.step.value = k + 1
                    self.motion.value = 0
            else:
                self.motion.value = min(100.0, pct + 100.0 * dt * speed / max(self.duration(k), 0.2))
            self._stop.wait(dt)

    def close(self) -> None:
        self._stop.set()
        self._playing.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
