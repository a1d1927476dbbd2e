# `make test` and `make demo` each bootstrap what they need (system libraries, .venv, the package).
PYTHON ?= python3.11
VENV_PY := .venv/bin/python

.PHONY: setup test test-fast demo docs gallery bench mutate mutate-sample clean

setup:
	@PYTHON=$(PYTHON) bash scripts/bootstrap.sh

# Tests run in one worker per core (pytest-xdist); a test file's tests stay in one worker, so the
# files that share a module fixture (a Ray batch, a window on the virtual display) run in order.
PYTEST := $(VENV_PY) -m pytest -n auto --dist loadfile

# Everything, as CI runs it.
test: setup
	$(PYTEST)

# All but the slow tests and the acceptance checks of the demo encoder's weights: a few minutes.
test-fast: setup
	$(PYTEST) -m "not slow and not acceptance"

# The built-in demo encoder on the procedural example vase: about four minutes on a 2-core CPU. One
# thread: the demo encoder's small ops gain nothing from a second, which a busy machine slows down.
# The reference recipe without its progressive encoding, whose ramp follows the run's length: over
# 300 iterations it would not open every Fourier frequency before the end.
demo: setup
	OMP_NUM_THREADS=1 $(VENV_PY) cli.py stylize examples/vase.obj "a blue and yellow striped vase" \
		--encoder demo --iterations 300 --no-progressive --out outputs/demo --overwrite
	@echo "outputs: outputs/demo (mesh.ply, mesh.obj, mesh.glb, mesh_textured.glb/.obj with texture.png, normal.png and displacement.png, render.png, render_textured.png, turntable.gif, loss.png, log.jsonl, config.json, field.pt, preview.ply/.json)"
	@echo "view it: $(VENV_PY) cli.py view outputs/demo"

# The pictures of docs/gallery.md (docs/images/gallery/, gallery.json and the page itself): the demo run
# above and a few more on procedural meshes, each the CLI with the demo encoder, two at a time (one
# thread each); about six minutes on a 2-core CPU. The run folders stay in outputs/gallery.
gallery: setup
	$(VENV_PY) tools/gallery.py --out-images docs/images/gallery --page docs/gallery.md --work outputs/gallery

# Mutation testing of the modules whose output a user sees (setup.cfg [mutmut] lists them and their
# tests); not in CI. mutate: every mutant, hours on 2 cores. mutate-sample: 40 mutants of each module
# drawn with a fixed seed (about half an hour), the figures docs/testing.md quotes.
MUTMUT := $(VENV_PY) -m mutmut
MUTATION := $(VENV_PY) scripts/mutation.py

mutate: setup
	$(VENV_PY) -m pip install -q mutmut==3.10.0
	rm -rf mutants
	$(MUTMUT) run || true
	$(MUTATION) report

mutate-sample: setup
	$(VENV_PY) -m pip install -q mutmut==3.10.0
	rm -rf mutants
	$(MUTMUT) run 'text2mesh.pipeline.settings.presets.x_apply_preset__mutmut_1' > /dev/null || true  # makes every mutant
	$(MUTATION) sample --per-module 40 --seed 0 > mutants/sample.txt
	$(MUTMUT) run $$(cat mutants/sample.txt) || true
	$(MUTATION) report --names mutants/sample.txt

# The docs site (Sphinx, Markdown pages in docs/) into docs/_build/html, every warning an error; the
# command-line reference pages are written again from the config dataclasses first. The build itself
# writes nothing into docs/, so the suite's build cannot hide committed pages that went stale.
docs: setup
	$(VENV_PY) tools/docs/cli_reference.py
	$(VENV_PY) -m sphinx -W --keep-going -q -b html docs docs/_build/html
	@echo "site: docs/_build/html/index.html"

bench: setup
	$(VENV_PY) bench/render.py
	$(VENV_PY) bench/encoder.py
	$(VENV_PY) bench/iteration.py

clean:
	rm -rf outputs .pytest_cache docs/_build
