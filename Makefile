# The two commands of the README. Both set everything up first (scripts/setup_venv.sh).
.PHONY: demo test setup

setup:
	@scripts/setup_venv.sh

demo: setup
	.venv/bin/vsa_demo --output out/demo

# Two runs: everything in parallel on both cores, then the end-to-end demo test alone, because
# it times a pipeline of processes that a loaded machine would starve.
# Then the apt route with colcon from PyPI: build, a node from install/, colcon test (about 80 s).
test: setup
	.venv/bin/python -m pytest -n 2 -q -m 'not exclusive'
	.venv/bin/python -m pytest -q -m exclusive
	scripts/colcon_check.sh
