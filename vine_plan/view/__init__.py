"""The 3D viewer (``vine-plan view``): plans, tasks and run logs in the browser, on viser.

:mod:`.scene` is the geometry (no viewer library), :mod:`.sources` reads what is viewed,
:mod:`.server` serves it, renders screenshots and writes recordings, :mod:`.browser` runs a
headless Chromium.
"""
