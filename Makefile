# Two entry points for a fresh clone: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test install install-dev demo-model bench cameras clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

# Deployment side only: what a board gets.
install: $(BIN)/python
	$(BIN)/pip install --quiet -e .

# Training side and test tools. torch is pinned: see pyproject.toml.
install-dev: $(BIN)/python
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[train,dev]'

demo: install
	$(BIN)/siwnet-infer examples/frames --calib examples/camera.yaml -o out/demo.csv
	@cat out/demo.csv

test: install-dev
	$(BIN)/python -m pytest -q

# The bundled SeeingThroughFog camera file and its copy in examples/, from the camera_info.
cameras: install
	$(BIN)/siwnet calibrate ground --intrinsics examples/seeingthroughfog_camera_info.yaml \
		--height 1.24 --near 6.5 --far 17.5 --left 2 --right 2 -o cameras/seeingthroughfog_stereo_left.yaml --force
	cp cameras/seeingthroughfog_stereo_left.yaml examples/camera.yaml

clean:
	rm -rf $(VENV) out build *.egg-info
