"""The 3-D view widget: a pyvista plotter whose frames go to a native child window.

pyvistaqt's ``QtInteractor`` is a ``QOpenGLWidget``: VTK renders into its framebuffers, the
widget blits them into its own, and Qt then composes the *whole* top-level window (the panel,
the tool bar, the status bar and the view) through OpenGL before every swap. On a software
renderer (llvmpipe under Xvfb) that composition costs 25–30 ms CPU a frame whatever VTK draws,
and grows with the window's area (docs/BENCHMARKS.md, issue 22). Here the same
``vtkGenericOpenGLRenderWindow`` draws in a native child window (a ``QWindow`` with its own
``QOpenGLContext``, embedded through ``QWidget.createWindowContainer``): a frame is VTK's render,
one blit into the child's back buffer and its swap; the rest of the window stays a raster
backing store that Qt repaints only where a widget changed.

``View`` keeps the interface the editor and the tests use: it is a ``QWidget`` that receives the
mouse, wheel and key events (the child window is transparent for input, so the pointer's events
reach ``View`` as for any widget, and ``QTest`` events sent to it work as before), a pyvista
``BasePlotter`` (``add_mesh``, ``screenshot``, ``camera``…) and VTK's interactor behind it. The
event handlers, the cursor plumbing and the render-signal logic are pyvistaqt's own functions
(``pyvistaqt.rwi.QVTKRenderWindowInteractor`` and ``pyvistaqt.QtInteractor``, MIT), reused as
they are; what differs is where the frame is shown (``_paint``).

While ``Scene.set_render_scale`` has shrunk the render window (drag frames on a slow renderer),
the blit scales the frame up with nearest filtering and skips the alpha pass: the renderer's
background is opaque (``BACKGROUND_ALPHA``). Full-resolution frames are blitted as pyvistaqt
does (linear filter, alpha set to 1), and every picture the program writes is read from VTK's
own framebuffer, so pictures are unchanged.
"""

from __future__ import annotations

import contextlib
import ctypes
from collections.abc import Iterator

import pyvista
from PySide6.QtCore import QEvent, QRect, QSize, Qt, QTimer, Signal
from PySide6.QtGui import QImage, QOpenGLContext, QSurface, QSurfaceFormat, QWindow
from PySide6.QtOpenGL import QOpenGLFramebufferObject
from PySide6.QtWidgets import QSizePolicy, QVBoxLayout, QWidget
from pyvista import global_theme
from pyvista.plotting import BasePlotter
from pyvistaqt import QtInteractor
from pyvistaqt.rwi import QVTKRenderWindowInteractor as _RWI
from vtkmodules.vtkRenderingOpenGL2 import vtkGenericOpenGLRenderWindow
from vtkmodules.vtkRenderingUI import vtkGenericRenderWindowInteractor

BACKGROUND_ALPHA = 1.0
GL_COLOR_BUFFER_BIT = 0x4000
GL_NEAREST = 0x2600
GL_LINEAR = 0x2601
GL_DRAW_FRAMEBUFFER = 0x8CA9
GL_SCISSOR_TEST = 0x0C11
GL_LEQUAL = 0x0203
GL_DEPTH_TEST = 0x0B71
GL_COLOR_ATTACHMENT0 = 0x8CE0


# The four below follow pyvistaqt 0.14.1's rwi.py and plotting.py (MIT), which keep them
# private: the surface format VTK renders with, the raw GL calls of the blit, and the
# interactor's stand-in once the view is closed.
def default_format() -> QSurfaceFormat:
    """Desktop OpenGL 3.2 core, double-buffered, 8-bit channels, no multisampling (VTK
    multisamples in its own framebuffers); desktop GL explicitly, as Wayland/EGL may hand back
    GLES, whose GLSL rejects VTK's shaders."""
    fmt = QSurfaceFormat()
    fmt.setRenderableType(QSurfaceFormat.RenderableType.OpenGL)
    fmt.setProfile(QSurfaceFormat.OpenGLContextProfile.CoreProfile)
    fmt.setVersion(3, 2)
    fmt.setSwapBehavior(QSurfaceFormat.SwapBehavior.DoubleBuffer)
    for set_size in (fmt.setRedBufferSize, fmt.setGreenBufferSize, fmt.setBlueBufferSize,
                     fmt.setDepthBufferSize, fmt.setAlphaBufferSize):  # fmt: skip
        set_size(8)
    fmt.setStencilBufferSize(0)
    fmt.setSamples(0)
    return fmt


def is_suitable_format(fmt: QSurfaceFormat) -> bool:
    """Whether VTK can render with contexts made from ``fmt``: desktop OpenGL asked for
    explicitly, the core profile, version 3.2 or newer."""
    return (fmt.renderableType() == QSurfaceFormat.RenderableType.OpenGL
            and fmt.profile() == QSurfaceFormat.OpenGLContextProfile.CoreProfile
            and (fmt.majorVersion(), fmt.minorVersion()) >= (3, 2))  # fmt: skip


class GLCalls:
    """The raw OpenGL entry points the blit needs, resolved through
    ``QOpenGLContext.getProcAddress`` and called through ctypes (the Qt bindings wrap no
    ``QOpenGLFunctions``); the context must be current when resolving and when calling."""

    SIGNATURES: dict[str, tuple] = {
        "glBindFramebuffer": (None, ctypes.c_uint, ctypes.c_uint),
        "glDrawBuffers": (None, ctypes.c_int, ctypes.POINTER(ctypes.c_uint)),
        "glIsEnabled": (ctypes.c_ubyte, ctypes.c_uint),
        "glEnable": (None, ctypes.c_uint),
        "glDisable": (None, ctypes.c_uint),
        "glColorMask": (None, ctypes.c_ubyte, ctypes.c_ubyte, ctypes.c_ubyte, ctypes.c_ubyte),
        "glClearColor": (None, ctypes.c_float, ctypes.c_float, ctypes.c_float, ctypes.c_float),
        "glViewport": (None, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int),
        "glClear": (None, ctypes.c_uint),
    }

    def __init__(self, context: QOpenGLContext) -> None:
        for name, (result, *args) in self.SIGNATURES.items():
            address = context.getProcAddress(name.encode())
            address = int(address) if address is not None else 0
            if address == 0:  # all of them are core in any OpenGL >= 3.0
                raise RuntimeError(f"could not resolve OpenGL function {name!r}")
            setattr(self, name, ctypes.CFUNCTYPE(result, *args)(address))

    def draw_buffer_attachment0(self) -> None:
        """glDrawBuffers(1, [GL_COLOR_ATTACHMENT0])."""
        self.glDrawBuffers(1, (ctypes.c_uint * 1)(GL_COLOR_ATTACHMENT0))


class _ClosedInteractor:
    """Takes the VTK interactor's place once the view is closed: Qt may still deliver an event
    or two, which do nothing."""

    def _ignore(self, *args, **kwargs) -> None:  # noqa: ANN002, ANN003
        return None

    SetDPI = EnterEvent = MouseMoveEvent = LeaveEvent = SetSize = _ignore
    SetEventInformation = ConfigureEvent = SetEventInformationFlipY = _ignore
    KeyReleaseEvent = CharEvent = _ignore


@contextlib.contextmanager
def _no_base_plotter_init() -> Iterator[None]:
    # PySide continues the cooperative __init__ chain past QWidget into BasePlotter (with no
    # arguments); pyvistaqt's QtInteractor silences it the same way.
    init = BasePlotter.__init__
    BasePlotter.__init__ = lambda *args, **kwargs: None
    try:
        yield
    finally:
        BasePlotter.__init__ = init


class _Surface(QWindow):
    """The native child window the frames are swapped into; it takes no input or focus."""

    def __init__(self, view: View, cradle: QWindow) -> None:
        super().__init__(cradle)  # a Qt parent: Qt owns the window, not its Python wrapper
        self.setSurfaceType(QSurface.SurfaceType.OpenGLSurface)
        self.setFormat(QSurfaceFormat.defaultFormat())
        self.setFlags(self.flags() | Qt.WindowType.WindowTransparentForInput
                      | Qt.WindowType.WindowDoesNotAcceptFocus)  # fmt: skip
        self.view = view

    def exposeEvent(self, event) -> None:  # noqa: ANN001, N802 - Qt override
        if self.isExposed():
            self.view._paint(render=True)  # noqa: SLF001 - the view's own paint


class View(QWidget, BasePlotter):
    """A pyvista plotter drawing into a native child window (module docstring).

    Parameters
    ----------
    parent : QWidget, optional
    off_screen : bool, optional
        pyvista's off-screen flag (no interactor).
    auto_update : float or bool
        Renders per second from a timer (``False``: none), as pyvistaqt's.
    multi_samples : int, optional
        The render window's multisamples (default: pyvista's theme).
    """

    render_signal = Signal()
    key_press_event_signal = Signal(vtkGenericRenderWindowInteractor, str)
    reduced = False  # set by ``Scene.set_render_scale``: the cheaper blit

    # pyvistaqt's functions, unchanged: VTK's event translation and cursor, the timers
    _CURSOR_MAP = _RWI._CURSOR_MAP
    _GetKeyCharAndKeySym = _RWI._GetKeyCharAndKeySym
    _GetCtrlShift = _RWI._GetCtrlShift
    _setEventInformation = _RWI._setEventInformation
    enterEvent = _RWI.enterEvent
    leaveEvent = _RWI.leaveEvent
    mousePressEvent = _RWI.mousePressEvent
    mouseDoubleClickEvent = _RWI.mousePressEvent  # what QOpenGLWidget's default does
    mouseReleaseEvent = _RWI.mouseReleaseEvent
    mouseMoveEvent = _RWI.mouseMoveEvent
    keyPressEvent = _RWI.keyPressEvent
    keyReleaseEvent = _RWI.keyReleaseEvent
    wheelEvent = _RWI.wheelEvent
    CursorChangedEvent = _RWI.CursorChangedEvent
    HideCursor = _RWI.HideCursor
    ShowCursor = _RWI.ShowCursor
    CreateTimer = _RWI.CreateTimer
    DestroyTimer = _RWI.DestroyTimer
    TimerEvent = _RWI.TimerEvent
    GetRenderWindow = _RWI.GetRenderWindow
    Finalize = _RWI.Finalize
    _cb_is_current = _RWI._cb_is_current
    _set_symbol_loader = _RWI._set_symbol_loader
    _remove_observers = _RWI._remove_observers
    _follow_parent = _RWI._follow_parent  # closes with its parent (the GL teardown in time)
    # and QtInteractor's plotter glue
    _render = QtInteractor._render
    _render_now = QtInteractor._render_now
    _auto_render = QtInteractor._auto_render
    render = QtInteractor.render
    _check_has_ren_win = QtInteractor._check_has_ren_win
    _setup_interactor = QtInteractor._setup_interactor
    _setup_key_press = QtInteractor._setup_key_press
    key_press_event = QtInteractor.key_press_event
    write_frame = QtInteractor.write_frame

    def __init__(
        self,
        parent: QWidget | None = None,
        off_screen: bool | None = None,
        auto_update: float | bool = 5.0,
        multi_samples: int | None = None,
    ) -> None:
        if not is_suitable_format(QSurfaceFormat.defaultFormat()):
            QSurfaceFormat.setDefaultFormat(default_format())
        self._url = None
        self._render_pending = False
        with _no_base_plotter_init():
            QWidget.__init__(self, parent)
        self._closing_parent = None
        self._follow_parent()
        self.setMouseTracking(True)
        self.setFocusPolicy(Qt.FocusPolicy.WheelFocus)
        self.setSizePolicy(QSizePolicy(QSizePolicy.Policy.Expanding,
                                       QSizePolicy.Policy.Expanding))  # fmt: skip
        self.setAttribute(Qt.WidgetAttribute.WA_OpaquePaintEvent)  # the child covers it all
        # Native from the start, so the child window is its child in the window system: a
        # ``winId()`` later (a grab of the view) would otherwise stack a new, empty native
        # window over the frames.
        self.setAttribute(Qt.WidgetAttribute.WA_NativeWindow)
        self._RenderWindow = vtkGenericOpenGLRenderWindow()
        self._RenderWindow.SetReadyForRendering(False)
        self._RenderWindow.SetFrameBlitModeToNoBlit()
        self._Iren = vtkGenericRenderWindowInteractor()
        self._Iren.SetRenderWindow(self._RenderWindow)
        self._ctx: QOpenGLContext | None = None
        self._gl = None
        self._in_paint = False
        self._frame_fresh = False  # VTK's framebuffer holds a frame not yet shown
        self._paint_queued = False
        self._torn_down = False
        self._active_button = Qt.MouseButton.NoButton
        self._save_x = self._save_y = 0
        self._save_modifiers = Qt.KeyboardModifier.NoModifier
        self._wheel_delta = 0
        self._Timer = QTimer(self)
        self._Timer.timeout.connect(self.TimerEvent)
        self._vtk_observers: list = []
        for obj, event, handler in (
            (self._RenderWindow, "WindowMakeCurrentEvent", self._cb_make_current),
            (self._RenderWindow, "WindowIsCurrentEvent", self._cb_is_current),
            (self._RenderWindow, "WindowFrameEvent", self._cb_frame),
            (self._RenderWindow, "CursorChangedEvent", self.CursorChangedEvent),
            (self._Iren, "CreateTimerEvent", self.CreateTimer),
            (self._Iren, "DestroyTimerEvent", self.DestroyTimer),
        ):
            self._vtk_observers.append((obj, obj.AddObserver(event, handler)))
        self._cradle = QWindow()  # the surface's first parent, until the container adopts it
        self.surface = _Surface(self, self._cradle)
        container = QWidget.createWindowContainer(self.surface, self)
        # The pointer's events land on this widget (the child is input-transparent).
        container.setAttribute(Qt.WidgetAttribute.WA_TransparentForMouseEvents)
        container.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(container)
        self.container = container

        BasePlotter.__init__(self)
        self.interactor = self
        if multi_samples is None:
            multi_samples = global_theme.multi_samples
        render_window = self._RenderWindow
        if BasePlotter.render_window.fset is not None:
            self.render_window = render_window
        else:
            self.ren_win = render_window
        render_window.SetMultiSamples(multi_samples)
        for renderer in self.renderers:
            renderer.view_isometric()
            render_window.AddRenderer(renderer)
        self.render_signal.connect(self._render)
        self.key_press_event_signal.connect(lambda obj, event: BasePlotter.key_press_event(
            self, obj, event))  # fmt: skip
        self.background_color = global_theme.background
        if off_screen is None:
            off_screen = pyvista.OFF_SCREEN
        self._setup_interactor(off_screen)
        if off_screen:
            render_window.SetOffScreenRendering(1)
        else:
            self._setup_key_press()
        self.render_timer = QTimer(parent=self)
        if float(auto_update) > 0.0:
            self.render_timer.timeout.connect(self._auto_render)
            self.render_timer.start(int(1000.0 / float(auto_update)))
        self._first_time = False  # BasePlotter: this plotter renders safely

    # -- pyvista / VTK interface -------------------------------------------------------------

    def __getattr__(self, item: str):  # noqa: ANN204 - as the vtkGenericRenderWindowInteractor
        iren = self.__dict__.get("_Iren")
        if iren is not None and hasattr(iren, item):
            return getattr(iren, item)
        base = BasePlotter.__dict__.get("__getattr__")
        if base is not None:
            return base(self, item)
        raise AttributeError(f"{type(self).__name__} has no attribute {item!r}")

    def Render(self) -> None:  # noqa: N802 - VTK's name
        self.update()

    def sizeHint(self) -> QSize:  # noqa: N802 - Qt override
        return QSize(400, 400)

    # -- the GL context and the frame ----------------------------------------------------------

    def _ensure_initialized(self) -> bool:
        """Create the child window's context and initialise VTK in it (once); True if ready.

        It works before the window is shown (the native child exists unmapped), so pictures
        and picking work on a view that never painted.
        """
        if self._ctx is not None:
            return True
        if self._torn_down or self._RenderWindow is None:
            return False
        self.surface.create()
        ctx = QOpenGLContext(self)
        ctx.setFormat(self.surface.requestedFormat())
        if not ctx.create() or not ctx.makeCurrent(self.surface):
            return False
        self._ctx = ctx
        self._gl = GLCalls(ctx)
        # VTK frees its GL objects while the context still lives (pyvistaqt's invariant 5).
        ctx.aboutToBeDestroyed.connect(self._teardown)
        rw = self._RenderWindow
        self._set_symbol_loader(rw)
        rw.OpenGLInitContext()
        rw.OpenGLInit()
        st = rw.GetState()
        st.Reset()
        st.vtkglDepthFunc(GL_LEQUAL)
        st.vtkglEnable(GL_DEPTH_TEST)
        rw.SetForceMaximumHardwareLineWidth(1)
        rw.SetReadyForRendering(True)
        rw.SetOwnContext(0)
        rw.OpenGLInitContext()
        self._resize_render_window()
        return True

    def _cb_make_current(self, obj, evt) -> None:  # noqa: ANN001 - VTK observer
        if self._ctx is None:
            self._ensure_initialized()
        elif QOpenGLContext.currentContext() is not self._ctx:
            self._ctx.makeCurrent(self.surface)

    def _cb_frame(self, obj, evt) -> None:  # noqa: ANN001 - VTK observer
        """A render finished (``plotter.render()``): show it at the next turn of the loop."""
        rw = self._RenderWindow
        if rw is None or self._in_paint:
            return
        if rw.GetDoubleBuffer() and not rw.GetSwapBuffers():
            return  # rendered to the back buffer only: not meant to be shown
        self._frame_fresh = self._ctx is not None
        self._queue_paint()

    def _queue_paint(self) -> None:
        if not self._paint_queued:
            self._paint_queued = True
            QTimer.singleShot(0, self._queued_paint)

    def _queued_paint(self) -> None:
        self._paint_queued = False
        self._paint(render=not self._frame_fresh)

    def update(self, *args) -> None:  # noqa: ANN002 - QWidget's overloads
        """Render the scene and show it at the next turn of the event loop."""
        self._frame_fresh = False
        self._queue_paint()

    def repaint(self, *args) -> None:  # noqa: ANN002
        """Render the scene and show it now."""
        self._paint(render=True)

    def setUpdatesEnabled(self, enable: bool) -> None:  # noqa: N802 - Qt's name
        """As ``QWidget``'s, for the child window too: no paint (no VTK call) while disabled,
        and a fresh one when enabled again."""
        super().setUpdatesEnabled(enable)
        if enable:
            self.update()

    def _render_into(self, target_id: int, rect: QRect, render: bool) -> bool:
        """Render (if ``render`` or the frame is stale) and blit into ``target_id``."""
        rw = self._RenderWindow
        if rw is None or not self._ensure_initialized() or not rw.GetReadyForRendering():
            return False
        self._ctx.makeCurrent(self.surface)
        st = rw.GetState()
        st.Reset()  # Qt may have touched GL since VTK's last call
        st.Push()
        st.vtkglDepthFunc(GL_LEQUAL)
        fresh, self._frame_fresh = self._frame_fresh, False
        if (render or not fresh) and not self._in_paint:
            self._in_paint = True
            try:
                iren = rw.GetInteractor()
                if iren is not None and iren.GetEnabled():
                    iren.Render()
                else:
                    rw.Render()
            finally:
                self._in_paint = False
        self._ctx.makeCurrent(self.surface)
        self._blit(target_id, rect)
        st.Pop()
        return True

    def _device_rect(self) -> QRect:
        dpr = self.devicePixelRatioF()
        return QRect(0, 0, max(1, round(self.width() * dpr)), max(1, round(self.height() * dpr)))

    def _paint(self, render: bool) -> None:
        """Show the frame in the child window (rendering it first if asked or stale)."""
        if self._torn_down or not self.surface.isExposed():
            return
        if not self.updatesEnabled():  # e.g. VTK busy on a reader thread (``open_mesh``)
            self._frame_fresh = False
            return
        target = 0 if self._ctx is None else self._ctx.defaultFramebufferObject()
        if self._render_into(target, self._device_rect(), render):
            self._ctx.swapBuffers(self.surface)

    def grabFramebuffer(self) -> QImage:  # noqa: N802 - QOpenGLWidget's name
        """Render the scene and return what the view shows, as an image."""
        if not self._ensure_initialized():
            return QImage()
        self._ctx.makeCurrent(self.surface)
        rect = self._device_rect()
        fbo = QOpenGLFramebufferObject(rect.size())
        if not self._render_into(fbo.handle(), rect, render=True):
            return QImage()
        self._ctx.makeCurrent(self.surface)
        return fbo.toImage()

    def _blit(self, target_id: int, rect: QRect) -> None:
        """VTK's display framebuffer into ``target_id`` over ``rect`` (pyvistaqt's blit and
        alpha pass at full resolution; nearest and no alpha pass while ``reduced``)."""
        rw, gl = self._RenderWindow, self._gl
        gl.glBindFramebuffer(GL_DRAW_FRAMEBUFFER, target_id)
        if target_id:  # a framebuffer object (a grab); the window's own draws to its back buffer
            gl.draw_buffer_attachment0()
        scissor = bool(gl.glIsEnabled(GL_SCISSOR_TEST))
        if scissor:  # the scissor clips glBlitFramebuffer
            rw.GetState().vtkglDisable(GL_SCISSOR_TEST)
            gl.glDisable(GL_SCISSOR_TEST)
        width, height = rw.GetSize()
        rw.BlitDisplayFramebuffer(0, 0, 0, width, height, rect.x(), rect.y(), rect.width(),
                                  rect.height(), GL_COLOR_BUFFER_BIT,
                                  GL_NEAREST if self.reduced else GL_LINEAR)  # fmt: skip
        if not self.reduced:
            gl.glColorMask(False, False, False, True)
            gl.glClearColor(0.0, 0.0, 0.0, 1.0)
            gl.glViewport(rect.x(), rect.y(), rect.width(), rect.height())
            gl.glClear(GL_COLOR_BUFFER_BIT)
            gl.glColorMask(True, True, True, True)
        if scissor:
            rw.GetState().vtkglEnable(GL_SCISSOR_TEST)
            gl.glEnable(GL_SCISSOR_TEST)

    def _resize_render_window(self) -> None:
        rw = self._RenderWindow
        if rw is None:
            return
        rect = self._device_rect()
        iren = rw.GetInteractor()
        if iren is not None:
            iren.UpdateSize(rect.width(), rect.height())
            iren.InvokeEvent("ConfigureEvent")
        else:
            rw.SetSize(rect.width(), rect.height())
        rw.SetDPI(round(72 * self.devicePixelRatioF()))
        self._frame_fresh = False

    def resizeEvent(self, event) -> None:  # noqa: ANN001, N802 - Qt override
        super().resizeEvent(event)
        self._resize_render_window()

    def changeEvent(self, event: QEvent) -> None:  # noqa: N802 - Qt override
        if event.type() == QEvent.Type.ParentChange and "_closing_parent" in self.__dict__:
            self._follow_parent()
        super().changeEvent(event)

    def showEvent(self, event) -> None:  # noqa: ANN001, N802 - Qt override
        self._frame_fresh = False  # the scene may have changed while hidden
        super().showEvent(event)

    # -- closing ------------------------------------------------------------------------------

    def _teardown(self) -> None:
        """Free VTK's GL resources with the context current, then the context (once)."""
        if self._torn_down:
            return
        self._torn_down = True
        with contextlib.suppress(RuntimeError):  # from aboutToBeDestroyed: Qt's part may be gone
            self.render_timer.stop()
        rw = self._RenderWindow
        if rw is not None:
            if self._ctx is not None:
                self._ctx.makeCurrent(self.surface)
            rw.Finalize()
            rw.SetReadyForRendering(False)
        self._remove_observers()
        if self._ctx is not None:
            self._ctx.doneCurrent()
            self._ctx = None
            self._gl = None

    def closeEvent(self, event) -> None:  # noqa: ANN001, N802 - Qt override
        self.render_timer.stop()
        super().closeEvent(event)

    def close(self) -> None:
        """Close the plotter and free its GL resources (returns None, as pyvistaqt's)."""
        if getattr(self, "_closed", True):  # closed already, or the constructor failed
            return
        self.render_timer.stop()
        if self._ctx is not None:
            self._ctx.makeCurrent(self.surface)
        BasePlotter.close(self)
        QWidget.close(self)
        self._teardown()
        self._Iren = _ClosedInteractor()
        for key in ("_RenderWindow", "renderer"):
            with contextlib.suppress(AttributeError):
                setattr(self, key, None)


__all__ = ["BACKGROUND_ALPHA", "View"]
