"""The web app (``cli.py app``): stylize from a browser or through its ``/stylize`` API.

``command`` adds the subcommand (without importing Gradio), ``server`` starts it, ``ui`` is the page
and the endpoint, ``jobs`` runs one job as the command line in a subprocess, ``running`` tracks the
running jobs, ``store`` keeps the data directory (a folder per user, uploads, cleanup).
"""
