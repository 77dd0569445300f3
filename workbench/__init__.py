"""workbench: energetic swarm control and identification of wheeled mobile robots.

The package follows the data flow of the thesis:

scenario (``config``) -> symbolic model (``models``) -> virtual controllers (``control``)
-> allocation (``allocation``) -> simulator (``simulation``) -> results (``results``)
-> figures (``plots``) and reports.
"""

__version__ = "0.1.0"
