"""Layer 5, what a person sees: the predicted cell in Meshcat (``prediction_marker.py``) and
Meshcat pages in a headless browser (``browser.py``)."""
