# Two entry points for a newcomer: `make demo` runs the main job, `make test` the tests.
# Each creates the virtual environment when it is missing or older than the lock or pyproject.toml:
# every dependency at the exact version and hash of requirements.lock, then the project itself.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
LOCK := requirements.lock
# pip is pinned as well: the one ensurepip puts in a venv changes with each Python release.
PIP_VERSION := 26.3.1
# `make lock` runs a pinned uv from a venv of its own, apart from the project's dependencies; the version
# is in the path so that changing it installs that uv.
UV_VERSION := 0.13.15
UV_VENV := build/uv-$(UV_VERSION)
UV := $(UV_VENV)/bin/uv

.PHONY: demo test test-perturbed bench lock clean

# --no-build-isolation: the editable install builds with the setuptools from the lock, not a fresh
# download of whatever is newest. The project's own byte code is compiled as pip compiles every other
# package's, so that a service's start reads it even where PYTHONDONTWRITEBYTECODE is set (an edited
# module's stale byte code is ignored and compiled again, as always).
$(STAMP): $(LOCK) pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet pip==$(PIP_VERSION)
	$(PY) -m pip install --quiet --require-hashes -r $(LOCK)
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	$(PY) -m compileall -q common services cli benchmarks
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/rtamp run pour

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest

# The twin's physical-outcome tests again from three starts nudged by about 1e-6 m and rad, standing in
# for CPUs whose floating point takes chaotic contacts elsewhere (services/twin/README.md).
test-perturbed: $(STAMP)
	for k in 1 2 3; do RTAMP_TWIN_PERTURB=$$k $(PY) -m pytest -m physics tests/services/twin || exit 1; done

bench: $(STAMP)
	$(VENV)/bin/rtamp bench bus

# Recompile the lock from pyproject.toml's ranges (its dependencies, the dev extra and the build-system
# requirement); pins the ranges still allow are kept, so delete the lock first to take the newest of all.
# It is for Linux x86-64 CPython 3.11 whatever machine runs it, with torch's CPU build from /opt/wheels:
# PyPI's torch for Linux is the CUDA build, which pulls in gigabytes of nvidia-* packages.
lock: $(UV)
	python3 -c 'import tomllib; print(*tomllib.load(open("pyproject.toml", "rb"))["build-system"]["requires"], sep="\n")' \
	| $(UV) pip compile pyproject.toml - --extra dev --python-version 3.11 --python-platform x86_64-manylinux_2_28 \
	  --find-links /opt/wheels --emit-find-links --generate-hashes --custom-compile-command 'make lock' --quiet -o $(LOCK)

$(UV):
	python3 -m venv $(UV_VENV)
	$(UV_VENV)/bin/pip install --quiet uv==$(UV_VERSION)

clean:
	rm -rf $(VENV) build *.egg-info
