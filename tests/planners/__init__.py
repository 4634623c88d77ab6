"""Tests of the planners (rhodec_mav/planners), one module per technique."""
