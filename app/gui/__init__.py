"""edgedeform's interactive editor (Qt, pyvistaqt).

Modules, from the bottom up:

``state``        the GUI's own files: recovery session, recent files (no Qt)
``records``      constraint values, undo steps and frames (no Qt)
``handles``      the model's regions and surface handles (no Qt)
``frames``       the model's drags and frames (no Qt)
``history``      the model's changes, undo and redo (no Qt)
``model``        the editing model: document, constraints, dirty flag, autosave (no Qt)
``overlays``     the scene's distortion colouring, rest ghost and help text
``picking``      the scene's camera, coordinates and picking
``scene``        actors in the 3-D view: surface, node spheres, graph lines, overlays
``buttons``      every press on the view gets its release (dialogs, focus loss)
``live``         live drag frames with coalescing, on the GUI thread or in a worker
``style``        the VTK interactor style: presses on nodes, handles, landmarks; the camera
``interaction``  picking and dragging nodes and handles: the editor glue
``workers``      graph building and mesh loading in a thread with progress and Cancel
``panel``        the side panel's widgets
``guard``        the title, one-sentence errors and ``guarded`` (every command)
``status``       status-bar fields
``actions``      actions, menus and tool bar, declared as data
``files``        file commands: Open, Save, sessions, recovery, screenshots
``builds``       Build graph and Cancel, the background task
``commands``     edit and view commands
``window``       the main window: wires Qt (view, panel, status bar) to the edit model
``signals``      SIGTERM and SIGHUP through the Qt event loop
``main``         ``run``: the QApplication for ``edgedeform gui``

Importing this package imports no Qt; ``model``, ``records``, ``handles``, ``frames``,
``history`` and ``state`` never do.
"""
