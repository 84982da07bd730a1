"""edgedeform application layer: command-line interface, rendering and GUI."""
