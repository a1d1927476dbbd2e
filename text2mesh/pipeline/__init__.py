"""The pipeline, one subpackage per concept, each importing only from those before it here.

``settings`` (what every command is told), ``render`` (cameras, rasterizers, shading), ``field`` (the
neural style field), ``anchor`` (the front-view search), ``train`` (one iteration), ``run`` (the run
folder and its record), ``outputs`` (what a finished run makes); ``stylize`` is the loop; ``apply``,
``bake``, ``evaluate``, ``morph``, ``report``, ``viewer``, ``batch`` and ``app`` (the web app) are the apps built
on them.
"""
