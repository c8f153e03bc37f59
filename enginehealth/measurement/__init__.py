"""Measured vibration records: reading, validation, processing and assessment.

``records`` reads CSV and WAV files (column names ``<component>_<quantity>_<unit>``),
``validate`` checks them, ``processing`` turns them into ISO-band velocity on a
crank-angle grid, and ``assess`` scores them with the same code as the model's scenarios
(``enginehealth assess``).
"""
