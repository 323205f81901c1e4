"""Our Drake models, described for the code that loads them: the ``package://`` URLs of
``models/`` (``package.py``) and the YuMi's kinematic facts (``yumi.py``). Used by the
systems (layer 3) and the workcell (layer 4); no Drake import of its own."""
