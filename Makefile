# Two entry points for a fresh clone: `make demo` and `make test`. While changing code:
# `make test-fast` and `make lint` (CONTRIBUTING.md).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test test-fast lint install install-dev demo-model demo-model-robust robustness-bench demo-int8 demo-tracks demo-tracks-int8 demo-bands bands-bench uncertainty-study bench cameras examples clean lock arm64-smoke arm64-smoke-s8s8 image test-minimums ort-versions

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

# Deployment side only: what a board gets.
install: $(BIN)/python
	$(BIN)/pip install --quiet -e .

# Training side and test tools. torch is pinned: see pyproject.toml. On CPython 3.11 (the
# image's Python) the runtime dependencies come from the image's lock first, so that the
# tests run the versions the image ships. Where npm exists, the Node.js consumer of a baked
# model (examples/node, tests/examples) gets onnxruntime-node from its lock file, with
# --ignore-scripts: its install script fetches GPU binaries (the CPU ones are in the package). Foxglove's MCAP
# reader (examples/mcap_reader, tests/ros) comes the same way.
install-dev: $(BIN)/python
	$(BIN)/pip install --quiet torch==2.13.0
	if $(BIN)/python -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then \
		$(BIN)/pip install --quiet --require-hashes --no-deps -r requirements/deploy.lock; fi
	$(BIN)/pip install --quiet -e '.[train,dev]'
	if command -v npm >/dev/null; then cd examples/node && npm ci --ignore-scripts --no-audit --no-fund --silent; fi
	if command -v npm >/dev/null; then cd examples/mcap_reader && npm ci --ignore-scripts --no-audit --no-fund --silent; fi

demo: install
	$(BIN)/siwnet-infer examples/frames --calib examples/camera.yaml -o out/demo.csv
	@cat out/demo.csv

test: install-dev
	$(BIN)/python -m pytest -q

# The developer loop installs once, and again only when the dependencies change.
DEV_INSTALLED := $(VENV)/.dev-installed
$(DEV_INSTALLED): pyproject.toml requirements/deploy.lock
	$(MAKE) install-dev
	touch $@

# Every package's tests but those marked slow (end-to-end runs, training, the browser): about two
# minutes on 2 cores. `make test` runs them all.
test-fast: $(DEV_INSTALLED)
	$(BIN)/python -m pytest -q -m 'not slow'

# Formatting and lint (ruff, [tool.ruff]) and types (mypy, [tool.mypy]: strict on runtime/,
# calibration/ and batch/), with the tools pinned in the [dev] extra.
lint: $(DEV_INSTALLED)
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .
	$(BIN)/python .ci/typecheck.py

# The base dependencies at their declared lower bounds (pyproject.toml, `==` on each) in an
# environment of their own, running the deployment-side tests (no torch; onnx only to build
# test models) and the bundled per-track models' (every output and its known answers). The test
# tools are held to the same pins, so nothing upgrades them.
MINIMUMS := build/minimums
test-minimums:
	rm -rf $(MINIMUMS) && mkdir -p $(MINIMUMS)
	$(PYTHON) deploy/minimum_versions.py pyproject.toml > $(MINIMUMS)/pins.txt
	$(PYTHON) -m venv $(MINIMUMS)/venv
	$(MINIMUMS)/venv/bin/pip install --quiet --upgrade pip
	$(MINIMUMS)/venv/bin/pip install --quiet -r $(MINIMUMS)/pins.txt -c $(MINIMUMS)/pins.txt pytest hypothesis scipy onnx
	$(MINIMUMS)/venv/bin/pip install --quiet --no-deps -e .
	$(MINIMUMS)/venv/bin/pip list --format=freeze | grep -i -E '^(numpy|onnxruntime|opencv-python-headless|pyyaml|simplejpeg)=='
	$(MINIMUMS)/venv/bin/python -m pytest -q -p no:cacheprovider tests/runtime tests/calibration tests/batch \
		tests/export/test_bundled_tracks_models.py

# Every onnxruntime release pip offers (1.15 on), one environment each: opens, results
# against the locked release, ms per frame (docs/deployment.md). Not in CI: minutes per release.
ort-versions: install-dev
	$(BIN)/python benchmarks/ort_versions.py --json build/ort-versions/matrix.json

# The bundled SeeingThroughFog camera file and its copy in examples/, from the camera_info,
# with the wheel tracks of a passenger car (1.55 m between the wheel centres, 0.5 m strips).
TRACK_WIDTH := 1.55
STRIP_WIDTH := 0.5
cameras: install
	$(BIN)/siwnet calibrate ground --intrinsics examples/seeingthroughfog_camera_info.yaml \
		--height 1.24 --near 6.5 --far 17.5 --left 2 --right 2 -o cameras/seeingthroughfog_stereo_left.yaml --force
	$(BIN)/siwnet calibrate tracks cameras/seeingthroughfog_stereo_left.yaml --track-width $(TRACK_WIDTH) --strip-width $(STRIP_WIDTH)
	cp cameras/seeingthroughfog_stereo_left.yaml examples/camera.yaml

# The example frames (all five surface states, one with a vehicle hiding part of the ROI)
# and the picture of them in the README, rendered with the example camera.
examples: install
	$(BIN)/siwnet synth --out examples --calib examples/camera.yaml --count 8 --seed 144 \
		--drive-frames 1 --quality 88 --workers 1 --overwrite --quiet
	$(BIN)/python -m siwnet.commands.contact_sheet examples -o docs/synth_examples.jpg

# Regenerate the deployment locks from the versions installed here (see deploy/write_lock.py).
lock:
	$(PYTHON) deploy/write_lock.py --why 'Install with: deploy/install.sh VENV requirements/deploy.lock SIWNET_WHEEL (as the Dockerfile does).' -o requirements/deploy.lock
	$(PYTHON) deploy/write_lock.py --package setuptools --why 'Builds the project wheel in the Dockerfile (pip wheel --no-build-isolation).' -o requirements/build.lock
	$(PYTHON) deploy/write_lock.py --pin onnxruntime==1.26.0 --arch aarch64 --why 'onnxruntime 1.26.0 instead of the deploy pin: 1.28 and later crash (SIGSEGV) on import under Debian 12'"'"'s qemu-user 7.2, 1.26.0 imports and runs there. Every other pin equals requirements/deploy.lock. Used by deploy/arm64_smoke.sh only.' -o requirements/arm64-smoke.lock

# siwnet-infer as aarch64 code under qemu-user, compared with x86-64 (slow: not in CI).
arm64-smoke:
	PYTHON=$(PYTHON) deploy/arm64_smoke.sh

# The same, plus the S8S8 int8 model of the bundled network held to the export's drift limits on
# aarch64: activation ranges and the int8 gate from the frames `make demo-int8` uses (240 synthetic
# frames of the example camera, seed 11; 300 others, one per drive, seed 77). With the 24 activation
# frames and 240 held-out frames (seed 4) it used before, the gate refuses every S8S8 model: one
# slush-at-dusk frame of that set moves 0.015-0.018 in each. Needs the [train] extra (make install-dev).
S8S8 := build/arm64-smoke-s8s8
arm64-smoke-s8s8: install-dev
	$(BIN)/siwnet synth --out $(S8S8)/activation --calib examples/camera.yaml --count 240 --seed 11 --overwrite --quiet
	$(BIN)/siwnet synth --out $(S8S8)/held-out --calib examples/camera.yaml --count 300 --seed 77 --drive-frames 1 \
		--overwrite --quiet
	$(BIN)/python deploy/int8_model.py --frames $(S8S8)/activation/frames --held-out $(S8S8)/held-out/labels.csv \
		--calib examples/camera.yaml --activations int8 -o $(S8S8)/siwnet-demo-s8s8.onnx
	ARM64_SMOKE_INT8=$(S8S8)/siwnet-demo-s8s8.onnx PYTHON=$(PYTHON) deploy/arm64_smoke.sh

# The Dockerfile built with podman on a stand-in Debian base and run on examples/frames,
# compared with the development install (which it brings; as root; minutes, so not in CI;
# see docs/deployment.md).
image: install-dev
	PYTHON=$(PYTHON) deploy/image_check.sh

# The bundled demo model from scratch: synthetic data, training, export (fp32 and int8),
# evaluation on a held-out synthetic test set, and models/MODEL_CARD.md. About an hour on 2 cores.
# Seeds: 1 training + validation (split by drive), 3 conformal set, 2 test set.
DEMO := work/demo
CAMERA := cameras/seeingthroughfog_stereo_left.yaml
DEMO_FRAMES ?= 1200
DEMO_CONFORMAL_FRAMES ?= 600
DEMO_TEST_FRAMES ?= 300
demo-model: install-dev
	$(BIN)/siwnet synth --out $(DEMO)/data --count $(DEMO_FRAMES) --seed 1 --overwrite --quiet
	$(BIN)/siwnet synth --out $(DEMO)/calib --count $(DEMO_CONFORMAL_FRAMES) --seed 3 --overwrite --quiet
	$(BIN)/siwnet synth --out $(DEMO)/test --count $(DEMO_TEST_FRAMES) --seed 2 --overwrite --quiet
	$(BIN)/siwnet split $(DEMO)/data/labels.csv --by group --ratios 0.85,0.15,0 --seed 0 --force
	start=$$(date +%s) && $(BIN)/siwnet train --config demo_model/train.yaml --train $(DEMO)/data/train.csv \
		--val $(DEMO)/data/val.csv --calib $(CAMERA) --out $(DEMO)/run && echo $$(( $$(date +%s) - start )) > $(DEMO)/train_seconds
	$(BIN)/siwnet export $(DEMO)/run/siwnet.pt --conformal-set $(DEMO)/calib/labels.csv --calib $(CAMERA) -o models/siwnet-demo.onnx
	$(BIN)/siwnet export $(DEMO)/run/siwnet.pt --conformal-set $(DEMO)/calib/labels.csv --calib $(CAMERA) \
		--quantize --activation-frames $(DEMO)/data/val.csv --held-out-frames $(DEMO)/calib/labels.csv \
		-o models/siwnet-demo-int8.onnx
	$(BIN)/siwnet eval --model models/siwnet-demo.onnx --data $(DEMO)/test/labels.csv --val $(DEMO)/calib/labels.csv \
		--calib $(CAMERA) --json --predictions $(DEMO)/predictions.csv > $(DEMO)/eval.json
	$(BIN)/siwnet eval --model models/siwnet-demo-int8.onnx --data $(DEMO)/test/labels.csv --val $(DEMO)/calib/labels.csv \
		--calib $(CAMERA) --json > $(DEMO)/eval-int8.json
	$(BIN)/python demo_model/model_card.py --eval $(DEMO)/eval.json --eval-int8 $(DEMO)/eval-int8.json \
		--predictions $(DEMO)/predictions.csv --metadata $(DEMO)/test/metadata.jsonl --config demo_model/train.yaml \
		--counts $$(( $$(wc -l < $(DEMO)/data/train.csv) - 1 )),$$(( $$(wc -l < $(DEMO)/data/val.csv) - 1 )),$(DEMO_CONFORMAL_FRAMES),$(DEMO_TEST_FRAMES) \
		--train-minutes $$(( $$(cat $(DEMO)/train_seconds) / 60 )) -o models/MODEL_CARD.md
	@cat models/MODEL_CARD.md

# The robust recipe as a fine-tune of the bundled fp32 model (a from-scratch `make demo-model`
# with it takes about an hour on 2 idle cores): stage 1 with the camera augmentations before the
# warp (demo_model/finetune.yaml, `init`: the bundled model, read back exactly), then stage 2 on
# frames degraded by fog, low light, blur, drops and snow with their true labels (stage2.degrade),
# exported with the conformal set into work/robust, beside the bundled model (the model card says
# why it is not bundled). Same data and seeds as demo-model.
ROBUST := work/robust
ROBUST_MODEL := $(ROBUST)/siwnet-demo-robust.onnx
demo-model-robust: install-dev
	$(BIN)/siwnet synth --out $(DEMO)/data --count $(DEMO_FRAMES) --seed 1 --overwrite --quiet
	$(BIN)/siwnet synth --out $(DEMO)/calib --count $(DEMO_CONFORMAL_FRAMES) --seed 3 --overwrite --quiet
	$(BIN)/siwnet synth --out $(DEMO)/test --count $(DEMO_TEST_FRAMES) --seed 2 --overwrite --quiet
	$(BIN)/siwnet split $(DEMO)/data/labels.csv --by group --ratios 0.85,0.15,0 --seed 0 --force
	mkdir -p $(ROBUST)
	sed 's|^init: .*|init: $(abspath models/siwnet-demo.onnx)|' demo_model/finetune.yaml > $(ROBUST)/finetune.yaml
	$(BIN)/siwnet train --config $(ROBUST)/finetune.yaml --train $(DEMO)/data/train.csv --val $(DEMO)/data/val.csv \
		--calib $(CAMERA) --out $(ROBUST)/run --loader-workers 1
	$(BIN)/siwnet export $(ROBUST)/run/siwnet.pt --conformal-set $(DEMO)/calib/labels.csv --calib $(CAMERA) -o $(ROBUST_MODEL)
	$(MAKE) robustness-bench

# The robustness table of the model card and benchmarks/README.md: the paper-recipe model and the
# bundled one side by side on three fresh synthetic seeds (one frame per drive), never trained on.
ROBUSTNESS_KINDS := jpeg,exposure:0.9/1.1/0.7/1.25,gamma:0.8/1.25,noise:3/8,blur:1/3,motion:5,shake:2,fog:0.4/0.6/0.8,low-light:0.5/0.3/0.15,h264,snow:0.1
robustness-bench: install-dev
	for seed in 41 42 43; do \
		$(BIN)/siwnet synth --out $(ROBUST)/bench/s$$seed --count 20 --seed $$seed --drive-frames 1 --overwrite --quiet || exit 1; \
		for model in models/siwnet-demo.onnx $(ROBUST_MODEL); do \
			$(BIN)/siwnet robustness --model $$model --data $(ROBUST)/bench/s$$seed/labels.csv --calib $(CAMERA) \
				--kinds $(ROBUSTNESS_KINDS) --seed $$seed --json > $(ROBUST)/bench/s$$seed-$$(basename $$model .onnx).json || exit 1; \
		done; done

# The bundled int8 model again from the bundled fp32 one (whose checkpoint is not in the
# repository), with the export's scheme and gate: activation ranges from 240 synthetic frames,
# written only if it passes the int8 gate on 300 others (every road state and lighting), whose
# figures go into its metadata. About 5 minutes on 2 cores.
INT8 := build/demo-int8
demo-int8: install-dev
	$(BIN)/siwnet synth --out $(INT8)/activation --calib examples/camera.yaml --count 240 --seed 11 --overwrite --quiet
	$(BIN)/siwnet synth --out $(INT8)/held-out --calib examples/camera.yaml --count 300 --seed 77 --drive-frames 1 \
		--overwrite --quiet
	$(BIN)/python deploy/int8_model.py --frames $(INT8)/activation/frames --held-out $(INT8)/held-out/labels.csv \
		--calib examples/camera.yaml -o models/siwnet-demo-int8.onnx

# The per-wheel-track model from whatever fp32 model models/siwnet-demo.onnx is: its backbone
# frozen, the track head trained on cached feature columns of synthetic split scenes, the
# whole-ROI outputs kept bit for bit; then scored on three fresh test seeds (benchmarks/README.md).
# Seeds: 101, 103, 105 and 106 point head (a hidden layer of 64, friction-balanced, with the
# left-right gap's error), 102 and 107 sigma head, 104 and 108 sigma scale (two frames per drive,
# as the test sets); 251-253 test (241-249 chose the hidden layer). About 15 minutes on 2 cores.
TRACKS := work/tracks
TRACKS_TEST_SEEDS ?= 251 252 253
TRACKS_SYNTH := $(BIN)/siwnet synth --calib $(CAMERA) --split-scenes 0.5 --overwrite --quiet
demo-tracks: install-dev
	$(TRACKS_SYNTH) --out $(TRACKS)/train --count 600 --seed 101
	$(TRACKS_SYNTH) --out $(TRACKS)/sigma --count 240 --seed 102
	$(TRACKS_SYNTH) --out $(TRACKS)/train2 --count 240 --seed 103
	$(TRACKS_SYNTH) --out $(TRACKS)/conformal --count 300 --seed 104 --drive-frames 2
	$(TRACKS_SYNTH) --out $(TRACKS)/train3 --count 900 --seed 105
	$(TRACKS_SYNTH) --out $(TRACKS)/train4 --count 900 --seed 106
	$(TRACKS_SYNTH) --out $(TRACKS)/sigma2 --count 600 --seed 107
	$(TRACKS_SYNTH) --out $(TRACKS)/conformal2 --count 300 --seed 108 --drive-frames 2
	$(BIN)/python demo_model/tracks_model.py --model models/siwnet-demo.onnx --calib $(CAMERA) \
		--train $(TRACKS)/train/labels.csv $(TRACKS)/train2/labels.csv $(TRACKS)/train3/labels.csv \
		$(TRACKS)/train4/labels.csv --sigma-set $(TRACKS)/sigma/labels.csv $(TRACKS)/sigma2/labels.csv \
		--conformal-set $(TRACKS)/conformal/labels.csv $(TRACKS)/conformal2/labels.csv --balance-friction --gap 1 \
		--point-hidden 64 --point-epochs 200 --point-frames-per-step 128 --point-weight-decay 1e-3 \
		--cache $(TRACKS)/cache \
		-o models/siwnet-demo-tracks.onnx
	for seed in $(TRACKS_TEST_SEEDS); do \
		$(TRACKS_SYNTH) --out $(TRACKS)/test-$$seed --count 200 --seed $$seed --drive-frames 2 || exit 1; \
		$(BIN)/siwnet eval --model models/siwnet-demo-tracks.onnx --data $(TRACKS)/test-$$seed/labels.csv \
			--calib $(CAMERA) --json > $(TRACKS)/eval-$$seed.json || exit 1; done
	$(BIN)/python benchmarks/track_goals.py $(foreach seed,$(TRACKS_TEST_SEEDS),$(TRACKS)/eval-$(seed).json)

# Picture-quality bands (docs/uncertainty.md) for each bundled model, fitted on its own outputs for
# 900 synthetic frames, one per drive (seed 31), each run clean and fogged, dimmed and blurred at
# random severities; then scored with siwnet robustness on three fresh seeds (87-89, 200 frames
# each) beside the model without bands. Run it after any target that rebuilds a bundled model.
# About 25 minutes on 2 cores.
BANDS := build/bands
BANDED_MODELS ?= siwnet-demo siwnet-demo-int8 siwnet-demo-tracks
BANDS_KINDS := fog:0.4/0.6,low-light:0.5/0.3,blur:2/3,exposure:0.9/1.1,jpeg:60,noise:3
demo-bands: install-dev
	$(BIN)/siwnet synth --out $(BANDS)/fit --calib $(CAMERA) --count 900 --seed 31 --drive-frames 1 --overwrite --quiet
	for model in $(BANDED_MODELS); do \
		$(BIN)/siwnet picture-bands --model models/$$model.onnx --data $(BANDS)/fit/labels.csv --calib $(CAMERA) \
			-o $(BANDS)/$$model.onnx && mv $(BANDS)/$$model.onnx models/$$model.onnx || exit 1; done
	$(MAKE) bands-bench

bands-bench: install-dev
	$(BIN)/python benchmarks/without_bands.py models/siwnet-demo.onnx $(BANDS)/siwnet-demo-no-bands.onnx
	for seed in 87 88 89; do \
		$(BIN)/siwnet synth --out $(BANDS)/bench-$$seed --calib $(CAMERA) --count 200 --seed $$seed --drive-frames 1 \
			--overwrite --quiet || exit 1; \
		for model in $(BANDS)/siwnet-demo-no-bands.onnx models/siwnet-demo.onnx; do \
			$(BIN)/siwnet robustness --model $$model --data $(BANDS)/bench-$$seed/labels.csv --calib $(CAMERA) \
				--kinds $(BANDS_KINDS) --seed $$seed --json > $(BANDS)/bench-$$seed-$$(basename $$model .onnx).json || exit 1; \
		done; done
	$(BIN)/python benchmarks/band_goals.py $(BANDS)/bench-8[789]-siwnet-demo-no-bands.json -- $(BANDS)/bench-8[789]-siwnet-demo.json

# The int8 per-track model from whatever models/siwnet-demo-tracks.onnx is, by the int8 export's recipe
# (deploy/int8_model.py: the network quantised, the track heads float): activation ranges from 240
# synthetic frames, half of them split scenes, written only if it passes the int8 gate, track outputs
# included, on 300 others (every road state and lighting, half split). About 5 minutes on 2 cores.
# With the recipe and tracks model of 2026-12-24 the gate refuses it (exit 1): the tracks drift p99
# 0.015-0.023 against the limit 0.01 (benchmarks/README.md, int8 of the tracks model).
TRACKS_INT8 := build/demo-tracks-int8
demo-tracks-int8: install-dev
	$(BIN)/siwnet synth --out $(TRACKS_INT8)/activation --calib $(CAMERA) --split-scenes 0.5 --count 240 --seed 11 \
		--overwrite --quiet
	$(BIN)/siwnet synth --out $(TRACKS_INT8)/held-out --calib $(CAMERA) --split-scenes 0.5 --count 300 --seed 78 \
		--drive-frames 1 --overwrite --quiet
	$(BIN)/python deploy/int8_model.py --model models/siwnet-demo-tracks.onnx --frames $(TRACKS_INT8)/activation/frames \
		--held-out $(TRACKS_INT8)/held-out/labels.csv --calib $(CAMERA) -o models/siwnet-demo-tracks-int8.onnx

# The sigma-head and fusion studies of docs/uncertainty.md on the bundled model's backbone:
# head inputs cached once per frame, then every stage-2 variant in seconds. Needs the
# data of `make demo-model` (work/demo/data, work/demo/calib).
STUDY := work/uncertainty
HEAD_INPUTS := $(BIN)/python demo_model/head_inputs.py models/siwnet-demo.onnx --calib $(CAMERA)
uncertainty-study: install-dev
	$(BIN)/siwnet synth --out $(STUDY)/heldout --count 400 --seed 4 --overwrite --quiet
	$(BIN)/siwnet synth --out $(STUDY)/indep --count 200 --seed 5 --drive-frames 1 --overwrite --quiet
	$(BIN)/siwnet synth --out $(STUDY)/drives-val --count 120 --seed 6 --drive-frames 20 --overwrite --quiet
	$(BIN)/siwnet synth --out $(STUDY)/drives-test --count 120 --seed 7 --drive-frames 20 --overwrite --quiet
	$(HEAD_INPUTS) $(DEMO)/data/train.csv --limit 300 -o $(STUDY)/cache/train.npz
	$(HEAD_INPUTS) $(DEMO)/data/val.csv -o $(STUDY)/cache/val.npz
	$(HEAD_INPUTS) $(DEMO)/calib/labels.csv --limit 300 -o $(STUDY)/cache/calib.npz
	for set in heldout indep drives-val drives-test; do \
		$(HEAD_INPUTS) $(STUDY)/$$set/labels.csv -o $(STUDY)/cache/$$set.npz || exit 1; done
	$(BIN)/python demo_model/sigma_study.py --cache $(STUDY)/cache --markdown
	$(BIN)/python demo_model/fusion_study.py --cache $(STUDY)/cache

# Engines side by side on 2 cores (benchmarks/RESULTS.md): PyTorch, onnxruntime fp32/int8, OpenVINO.
# PyTorch runs the demo training run's checkpoint when `make demo-model` left one, else the
# checkpoint read back exactly from the bundled fp32 model. `make bench BENCH_ARGS=--quick`
# checks the command in a minute and writes its table to build/bench-quick.md instead.
BENCH_CHECKPOINT := $(or $(wildcard $(DEMO)/run/siwnet.pt),models/siwnet-demo.onnx)
BENCH_ARGS ?=
bench: install-dev
	$(BIN)/pip install --quiet -e '.[bench]'
	$(BIN)/python benchmarks/compare_engines.py --model models/siwnet-demo.onnx --int8 models/siwnet-demo-int8.onnx \
		--checkpoint $(BENCH_CHECKPOINT) --frames examples/frames --calib examples/camera.yaml \
		$(if $(filter --quick,$(BENCH_ARGS)),--output build/bench-quick.md) $(BENCH_ARGS)

clean:
	rm -rf $(VENV) out build *.egg-info
