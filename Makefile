# make env    provision the FEniCSx environment if needed (docker/provision)
# make test   reduced-model tests and docker/run's host tests in a fresh host
#             venv, then every other test inside the environment, then the
#             MPI-marked tests on 2 ranks
# make demo   the reduced model's figures into results/figures, then the 3D reference
#             for fig3b (Table I, W = L, medium level: 0.4 % from the fine level) on 2 MPI
#             ranks into results/fig3b-table1-wL
# make validate  the twelve appendix scenes at three levels against the reduced model:
#             validation/report.md (about half an hour on 2 cores)
# make design the design loop (ehd3d design) for the twelve appendix scenes against the 3D
#             reference: validation/design/report.md (about an hour on 2 cores)
# make docs   the documentation (Sphinx, docs/) as HTML into build/docs, warnings as
#             errors, its tutorials executed, in a throw-away venv with the docs extra;
#             part of make test (about 1.5 minutes)
# make image  build docker/Dockerfile (docker, else podman) and run make test
#             inside it in a RUN step (docker/build-image; not part of make test)
# make clean  remove what builds and tests leave in the checkout
#             (make clean-env also deletes the cached root filesystems)

SHELL := bash
.SHELLFLAGS := -euo pipefail -c
PYTHON ?= python3
RUN := docker/run

# Append `|| $(no_tests)` to a pytest command: pytest's exit status 5 means
# it selected no test, which here is a failure with its own message, never
# a silent pass; other statuses pass through.
no_tests = { status=$$?; if [ $$status -eq 5 ]; then \
	echo "make: error: pytest selected no tests (exit 5) in 'make $@'" >&2; status=1; \
	elif [ $$status -eq 124 ]; then \
	echo "make: error: 'make $@' stopped at its time limit (a hang?): see TEST_TIMEOUT and MPI_TIMEOUT in the Makefile" >&2; \
	status=1; fi; exit $$status; }

# A hang (an MPI rank that waits for ever) ends the pass instead of the CI's
# 90 minutes: seconds per pass, about ten times what it takes here.
TEST_TIMEOUT ?= 1800
MPI_TIMEOUT ?= 600

.PHONY: env test test-host docs test-env test-mpi demo validate design image clean clean-env

env:
	docker/provision

test: env test-host docs test-env test-mpi

# The reduced model on the host's own Python, in a throw-away venv holding
# only the installed project and its declared test dependencies: proves
# that ehd_reduced needs nothing but numpy and scipy. pytest runs from the
# temporary directory so that it imports the installed package, not the
# checkout. The tests marked `host` (docker/run called from the host) run
# here too, and only here.
test-host:
	tmp=$$(mktemp -d); trap 'rm -rf "$$tmp"' EXIT; \
	$(PYTHON) -m venv "$$tmp/venv"; \
	"$$tmp/venv/bin/pip" install --disable-pip-version-check -q ".[test]"; \
	cd "$$tmp"; \
	"$$tmp/venv/bin/python" -m pytest -p no:cacheprovider -m "not dolfinx" "$(CURDIR)/tests" || $(no_tests)

# The documentation, in a throw-away venv holding the docs extra (Sphinx, MyST, myst-nb, furo;
# pinned in pyproject.toml) and the project's own dependencies: warnings are errors (-W, every
# one listed: --keep-going), so a broken page, a dead link, a tutorial that fails or a docstring
# that is not valid reStructuredText fails make test. The tables and the command-line reference
# are generated from the project's records and parsers (docs/_ext/ehd_docs.py); the FEniCSx
# modules are mocked. DOCS_TIMEOUT (s) stops a hung tutorial kernel.
DOCS_OUT ?= build/docs
DOCS_TIMEOUT ?= 900
docs:
	tmp=$$(mktemp -d); trap 'rm -rf "$$tmp"' EXIT; \
	$(PYTHON) -m venv "$$tmp/venv"; \
	"$$tmp/venv/bin/pip" install --disable-pip-version-check --no-compile -q ".[docs]"; \
	rm -rf "$(DOCS_OUT)"; \
	OPENBLAS_NUM_THREADS=1 timeout -k 30 $(DOCS_TIMEOUT) "$$tmp/venv/bin/python" -m sphinx -W --keep-going -q \
		-b html -d "$$tmp/doctrees" docs "$(DOCS_OUT)" || { status=$$?; [ $$status -ne 124 ] || \
		echo "make: error: 'make docs' stopped at its time limit (DOCS_TIMEOUT, $(DOCS_TIMEOUT) s)" >&2; exit $$status; }; \
	echo "make docs: $(DOCS_OUT)/index.html"

test-env: env
	timeout -k 30 $(TEST_TIMEOUT) $(RUN) python3 -m pytest -m "not host" tests || $(no_tests)

test-mpi: env
	timeout -k 30 $(MPI_TIMEOUT) $(RUN) mpirun -n 2 python3 -m pytest -p no:cacheprovider --color=no -m mpi tests || $(no_tests)

demo: env
	$(RUN) python3 -m ehd_reduced figures --out results/figures
	$(RUN) mpirun -n 2 python3 -m ehd3d run scenes/fig3b-table1-wL.toml --level medium --out results/fig3b-table1-wL
	@echo
	@echo "make demo: reduced-model figures (paper figures 2-9) in results/figures/"
	@echo "make demo: 3D reference of fig3b (Table I, W = L) in results/fig3b-table1-wL/:"
	@echo "           gap.png (3D against the reduced model: Winkler, extended, extended with the span film), layer.png,"
	@echo "           gap_midplane.csv, gap_spanwise.csv, run.json, fields/ (ParaView: VTX .bp)"

validate: env
	$(RUN) python3 -m ehd3d validate --out validation --ranks 2

design: env
	$(RUN) python3 -m ehd3d design-report --ranks 2 --out validation/design

image:
	docker/build-image

clean:
	rm -rf build dist *.egg-info .pytest_cache .hypothesis results out
	find . -name __pycache__ -type d -prune -exec rm -rf {} +

clean-env:
	docker/provision --remove
