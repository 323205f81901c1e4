"""Layer 3: Drake LeafSystems, each a thin adapter from ports to the learning layer or to
Drake. They run at low-rate periodic events; per-step physics and joint control stay in
the plant (C++)."""
