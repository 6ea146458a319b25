# Two commands a new user needs: `make demo` (the main job) and `make test` (the suite).
# Each creates .venv on first use and installs the package with what it needs. `make soak`: an hour of
# simulated time and 1000 instantiate/free cycles of the FMU in one process (`continuum-arm soak`).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test soak bench docs clean

$(STAMP): pyproject.toml
	test -d $(VENV) || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/continuum-arm demo

# The Ecos tests need Intel TBB (libtbb.so.12, Debian's libtbb12: ecospy's `ecos` program and libecosc
# link it). When it is missing, root with apt-get (as CI is: .ci/run) installs it; anyone else runs the
# suite without it, and those tests are skipped with the reason (the check: tests/requirements_of_hosts.py).
APT_INSTALL = apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq

test: $(STAMP)
	@if ! $(BIN)/python tests/requirements_of_hosts.py; then \
	    if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	        echo "make test: installing it: $(APT_INSTALL) libtbb12"; \
	        if { $(APT_INSTALL) libtbb12; }; then \
	            $(BIN)/python tests/requirements_of_hosts.py || echo "make test: the Ecos tests will be skipped"; \
	        else \
	            echo "make test: apt-get failed; the Ecos tests will be skipped"; \
	        fi; \
	    else \
	        echo "make test: not root with apt-get, so not installed; the Ecos tests will be skipped"; \
	    fi; \
	fi
	$(BIN)/python -m pytest -n auto --dist loadfile

soak: $(STAMP)
	$(BIN)/continuum-arm soak

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[bench]'
	$(BIN)/continuum-arm bench

# The documentation site: docs/*.md and the API pages generated from the docstrings, into build/site.
# --strict: a broken link, a missing page or a docstring that does not render fails the build.
docs: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[docs]'
	$(BIN)/mkdocs build --strict --site-dir build/site

clean:
	rm -rf $(VENV) build/*.fmu build/site results
