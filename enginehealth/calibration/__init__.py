"""Fitting the model to an engine: calibration (model updating) from healthy records.

``features``  the log levels a calibration fits (overall, sectors, order bands), for a
              measured record with its scatter and for a model cycle with derivatives
``priors``    what is known of each parameter before the records (distribution, spread)
``fit``       the maximum-a-posteriori fit with CVODES sensitivities, its uncertainty
"""
