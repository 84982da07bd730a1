"""The 3-D view widget: pyvistaqt's ``QtInteractor`` with a cheaper blit for reduced-resolution
drag frames.

pyvistaqt's widget shows each VTK frame by blitting VTK's framebuffer into the widget's with
linear filtering and then clearing the target's alpha to 1 (so a compositor does not blend the
window with what is behind it). While ``Scene.set_render_scale`` has shrunk the render window
(drag frames on a slow renderer), the view blits with nearest filtering and skips the alpha
pass: the renderer's background is opaque (``BACKGROUND_ALPHA``), so every pixel of the frame
already has alpha 1. On llvmpipe both passes are full-view fragment work, about 5 ms of a
drag frame's CPU time (docs/BENCHMARKS.md). Full-resolution frames keep pyvistaqt's blit, so
every picture after a release is drawn as before.
"""

from __future__ import annotations

from pyvistaqt import QtInteractor

BACKGROUND_ALPHA = 1.0
GL_COLOR_BUFFER_BIT = 0x4000
GL_NEAREST = 0x2600
GL_DRAW_FRAMEBUFFER = 0x8CA9
GL_SCISSOR_TEST = 0x0C11


class View(QtInteractor):
    """``QtInteractor`` whose blit is cheaper while ``reduced`` (set by the scene)."""

    reduced = False

    def _blit(self, target_id, rect) -> None:  # noqa: ANN001 - pyvistaqt's signature
        # pyvistaqt's private members: without them (another pyvistaqt) its own blit serves.
        rw, gl = getattr(self, "_RenderWindow", None), getattr(self, "_gl", None)
        usable = rw is not None and hasattr(gl, "draw_buffer_attachment0")
        if not self.reduced or not usable:
            return super()._blit(target_id, rect)
        gl.glBindFramebuffer(GL_DRAW_FRAMEBUFFER, target_id)
        gl.draw_buffer_attachment0()
        scissor = bool(gl.glIsEnabled(GL_SCISSOR_TEST))
        if scissor:  # the scissor clips glBlitFramebuffer
            rw.GetState().vtkglDisable(GL_SCISSOR_TEST)
            gl.glDisable(GL_SCISSOR_TEST)
        width, height = rw.GetSize()
        rw.BlitDisplayFramebuffer(0, 0, 0, width, height, rect.x(), rect.y(), rect.width(),
                                  rect.height(), GL_COLOR_BUFFER_BIT, GL_NEAREST)  # fmt: skip
        if scissor:
            rw.GetState().vtkglEnable(GL_SCISSOR_TEST)
            gl.glEnable(GL_SCISSOR_TEST)
        return None
