"""The live dashboard: a zenoh client in its own process that serves one page of strip charts.

``bridge`` takes samples off zenoh (callbacks that only append to a deque), ``hub``
decimates state for browsers and fans everything out to them (events never dropped),
``server`` is the aiohttp application (the page, Server-Sent Events, the guarded
command endpoint).  ``static/`` ships with the package: the page, its script and the
vendored uPlot chart library with its licence (no CDN: a lab PC may be offline).
"""
