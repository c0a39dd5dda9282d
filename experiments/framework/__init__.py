"""The runner and everything around it; no reproduction lives here.

============== ==========================================================================
module         what it does
============== ==========================================================================
``cli``        ``python -m experiments {run,reproduce,compare,list,show}``
``registry``   finds the reproductions (one package per folder) and reads their ``EXPERIMENT``
``experiment`` ``Experiment`` (the record a reproduction declares), ``Grid``, ``Chunk``
``config``     YAML configs -> typed, validated ``Config`` dataclasses; paths; fingerprints
``runner``     runs the chunks (host-side or ``jit(vmap(simulate))``), writes a run folder
``checkpoint`` one orbax checkpoint per chunk, ``--resume``
``rundir``     run-folder rules and the one-run-per-folder lock
``io``         atomic writes (JSON, YAML, npz, PNG, text)
``report``     ``Results``, paper-vs-ours tables, ``docs/reproduction.md``
``compare``    ``python -m experiments compare``
``show``       ``python -m experiments show``: config keys, types, defaults, help
``progress``   the progress bar inside a chunk
============== ==========================================================================
"""
