"""The results campaign of this repository: the sweep specs in ``specs/``, run in order by
``run.run_campaign``, their finished runs' small files collected into ``research/results/campaign/``, and
``report`` turning those files into the tables and plots of ``docs/results/README.md`` (``datasets``:
the dataset statistics of ``docs/datasets.md``). ``python -m research.campaign --help``."""
