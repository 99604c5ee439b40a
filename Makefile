# The two commands of the README. Both set everything up first (scripts/setup_venv.sh).
.PHONY: demo test setup

setup:
	@scripts/setup_venv.sh

demo: setup
	.venv/bin/vsa_demo --output out/demo

test: setup
	.venv/bin/python -m pytest -n 2 -q
