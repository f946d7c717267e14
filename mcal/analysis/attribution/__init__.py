"""Attribution (``mcal infer``, and ``mcal calibrate``'s failing units): from a unit's measured
coefficients or raw outputs, the posterior of the turntable's tilt and of the unit's changes,
and the verdict on whether a tolerance failure comes from the table or from the unit.

The package, by job:

- :mod:`.problem` — the inference problem resolved from the campaign;
- :mod:`.priors`, :mod:`.slab` — the tilt's mixture prior and the unit's spike-and-slab
  (a scale-free slab, its closed-form terms);
- :mod:`.likelihood` — the Gaussian likelihood of the data given the tilt, with the changes
  integrated out, and its compiled terms (:mod:`._numba_terms`);
- :mod:`.modes`, :mod:`.sampling`, :mod:`.posterior`, :mod:`.full`, :mod:`.numbers` — the
  tilt's modes, the sampler and the importance draws, the tilt fit (closed form or full
  dimensional), and the posterior numbers;
- :mod:`.attribute` — one unit's or a batch's attribution (:func:`~.attribute.attribute`),
  :mod:`.verdict` — a unit's verdict from its fit (:func:`~.verdict.summarise`), with the
  model checks of :mod:`.checks` (the fit check, the data-alone comparison);
  :mod:`.pooling` — units sharing a table and session, judged together;
- :mod:`.decision` — the verdict rules; :mod:`.results` — the typed verdicts;
  :mod:`.wording` — their words;
- :mod:`.validation` — prior-predictive calibration studies of the probabilities.

Nothing is imported here: a command that reads a verdict type does not load the sampler.
"""
