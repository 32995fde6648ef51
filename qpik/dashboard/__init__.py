"""The browser dashboard: live plots and controls beside the 3-D view (``viz/``)."""
