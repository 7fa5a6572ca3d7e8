"""What the single and the vector env share for rendering: a lazily built renderer and window.

The drawing library (:mod:`cbf_gym.viz.rendering`) is imported only when a frame is drawn; the renderer and the
window are not pickled (they are rebuilt on the next :meth:`RenderHost._present`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.safety_state import SafetyState

__all__ = ["RenderHost"]


class RenderHost:
    """Mixin: ``_present`` draws a snapshot and shows or returns it; ``_close_window``; pickling without them."""

    render_mode: str | None
    metadata: dict[str, Any]
    _renderer: Any = None
    _window: Any = None
    _overlay: tuple[Any, Any] | None = None

    def set_render_overlay(self, info: Any = None, plan_path: Any = None) -> None:
        """Draw what a safety filter did on the next frames: its step ``info`` and the verified plan's path.

        A filter calls this before it steps the env (so ``"human"`` frames drawn inside ``step`` show it); ``None``
        switches the overlay off. Data only (:func:`cbf_gym.viz.overlay.draw_filter_overlay` draws it).

        Args:
            info: The filter's per-step info (``filter_*`` keys), or ``None``.
            plan_path: Points (x [m], y [m]) of the verified plan over T, shape (K, 2), or ``None``.
        """
        self._overlay = None if info is None else (info, plan_path)

    def _present(self, state: SafetyState, bounds: Callable[[], tuple[float, float, float, float]],
                 trail: list[Any], tolerance: float) -> NDArray[np.uint8] | None:
        """Draw ``state`` (the renderer is built on first use for the view ``bounds()`` [m]).

        Returns:
            The RGB frame in ``"rgb_array"`` mode; ``None`` in ``"human"`` mode, after showing it in the window.
        """
        from cbf_gym.viz import rendering  # lazy: the drawing library loads only when rendering

        if self._renderer is None:
            self._renderer = rendering.Renderer(bounds())
        frame = self._renderer.draw(state, trail, tolerance)
        if self._overlay is not None:
            from cbf_gym.viz.overlay import draw_filter_overlay

            frame = draw_filter_overlay(frame, self._renderer.view, self._overlay[0], state,
                                        plan_path=self._overlay[1])
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = rendering.Window(self.metadata["render_fps"])
        self._window.show(frame)
        return None

    def _close_window(self) -> None:
        """Close the window, if any (safe to call twice), and drop the renderer."""
        if self._window is not None:
            self._window.close()
            self._window = None
        self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # drawing objects are rebuilt on the next render()
        state["_window"] = None
        return state
