"""Layer 4, the workcell: scenario files (``scenario.py``), the station diagram built from
them (``station.py``) and the collaboration diagram with the loop that runs it
(``simulation.py``)."""
