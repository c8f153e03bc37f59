"""Fitting the model to an engine's records: calibration (model updating) from healthy
records, and the severity of a flagged fault.

``features``  the log levels a calibration fits (overall, sectors, order bands), for a
              measured record with its scatter and for a model cycle with derivatives
``priors``    what is known of each parameter before the records (distribution, spread)
``fit``       the maximum-a-posteriori fit with CVODES sensitivities, its uncertainty
``severity``  how large a flagged fault is: the model's fault field fitted to one record
              over a library of simulated runs (profile-likelihood interval)

Both fit the model to a record: calibration the healthy engine's parameters and gains,
severity one fault field of a diagnosed fault.
"""
