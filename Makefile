# Aliases for dev.sh, which needs only sh and Python (a bare Debian has no make).
.PHONY: setup demo test clean
setup demo test:
	sh dev.sh $@
clean:
	rm -rf .venv .pytest_cache .mypy_cache .ruff_cache .hypothesis
