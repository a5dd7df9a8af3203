"""Identification: a robot's parameters from its own logs (docs/identification.md).

- :mod:`~mkrobot.identification.log`: the experiment log (CSV with a units row);
- :mod:`~mkrobot.identification.record`: the log of a simulated run;
- :mod:`~mkrobot.identification.regressor` and :mod:`~mkrobot.identification.base`: the
  equations of motion as linear in the standard parameters, and their identifiable base set;
- :mod:`~mkrobot.identification.windows`, :mod:`~mkrobot.identification.precision`,
  :mod:`~mkrobot.identification.estimate`: the windowed equations and their weighted least
  squares;
- :mod:`~mkrobot.identification.physical`: the physically consistent values (IPOPT);
- :mod:`~mkrobot.identification.validation`: the held-out part of the log;
- :mod:`~mkrobot.identification.identify`: the steps in order;
- :mod:`~mkrobot.identification.design`: an exciting experiment, as a path file.
"""
