"""This repository's own research with seqrl: the results campaign behind docs/results/README.md and the
investigations it led to. It uses seqrl's public API and is not part of the installed package."""
