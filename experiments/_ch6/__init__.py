"""Code shared by the Ch. 6 reproductions ``ch6_frozen_lake``, ``ch6_acrobot`` and ``ch6_zermelo``
(Fig. 6.1 and its Zermelo extension); not an experiment itself (the leading underscore keeps the
registry from taking it for one).

Modules: ``protocol`` (``BaseConfig``, ``METHODS``: name -> ``MethodSpec(build, label,
style, masked)``, ``runs``, ``NAN_METRICS``, ``num_chunks``), ``run`` (``simulate_for``,
``simulate_seed``: one seed's task sequences and every method's run on them), ``checks`` (the
statistics X-1 ... X-4) and ``report`` (``summarize``: metrics, figure, CSV and report of one
Fig. 6.1 row; it never imports ``run``).
"""
