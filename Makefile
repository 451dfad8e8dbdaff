# cmws: the README's two set-up commands are `make demo` and `make test`.
# Only the Rust toolchain is needed: cfitsio is built from the bundled sources (fitsio-src).

CARGO   ?= cargo
DEMO    ?= reports/demo
DESIGNS := hmws-zernike6 hmws-zernike14 wht-hmws-zernike6 \
           cmws-zernike6-app180 cmws-zernike6-app180-compensated cmws-fourier6-app90 \
           cmws-zernike14-app180
PAPER   ?= reports/paper
SCENARIOS := defocus-scan broadband-seeing lab-calibration cmws-ncpa
CMWS    := target/release/cmws

.PHONY: ncpa demo paper test bench compare lint build clean reduce reports fuzz fuzz-mutants cluster-test stream-demo layouts python python-test readme-check

build:
	$(CARGO) build --release

## The main job on the embedded default: generate the default synthetic archives (FITS and
## MCAP with truth) under reports/demo/archives/, reduce the lab calibration, the focus scan
## (on the lab's scale and rotation: no seeing pulls the copies' centroids there; see
## pipelines/README.md), the broadband seeing run and sensor A's dark hole behind extreme AO
## with drifting non-common-path aberrations (with reports), build every shipped
## design and write its products, pictures and response curve under reports/demo/.
demo: build
	@mkdir -p $(DEMO)/archives
	@for s in $(SCENARIOS); do \
	  $(CMWS) simulate data/scenarios/$$s.toml --format both --out $(DEMO)/archives/$$s || exit $$?; \
	done
	$(CMWS) calibrate pipelines/lab-calibration.toml --input $(DEMO)/archives/lab-calibration \
	  --out $(DEMO)/lab-calibration-reduced
	$(CMWS) reduce pipelines/defocus-scan.toml --input $(DEMO)/archives/defocus-scan \
	  --out $(DEMO)/defocus-scan-reduced \
	  --set register.geometry_from=$(abspath $(DEMO))/lab-calibration-reduced/geometry.json
	$(CMWS) report $(DEMO)/defocus-scan-reduced
	$(CMWS) reduce pipelines/broadband-seeing.toml --input $(DEMO)/archives/broadband-seeing \
	  --out $(DEMO)/broadband-seeing-reduced
	$(CMWS) report $(DEMO)/broadband-seeing-reduced
	$(CMWS) reduce pipelines/cmws-ncpa.toml --input $(DEMO)/archives/cmws-ncpa \
	  --out $(DEMO)/cmws-ncpa-reduced
	$(CMWS) report $(DEMO)/cmws-ncpa-reduced
	@for d in $(DESIGNS); do \
	  $(CMWS) design build data/designs/$$d.toml --out $(DEMO)/$$d || exit $$?; \
	  mode=$$(case $$d in *fourier*) echo f1s;; *) echo 4;; esac); \
	  $(CMWS) response-curve data/designs/$$d.toml --mode $$mode --amplitudes -2:2:81 \
	    --out $(DEMO)/$$d/response_$$mode.csv --plot $(DEMO)/$$d/response_$$mode.png || exit $$?; \
	done
	@echo "reports: $(DEMO)/{defocus-scan,broadband-seeing,cmws-ncpa}-reduced/report.html"
	@echo "demo products: $(DEMO)/ (also $(DEMO)/hmws-zernike6/psf.png and response_4.png)"

## Reduce an archive: make reduce ARCHIVE=dir PIPELINE=pipelines/x.toml [OUT=dir] [SHARDS=n]
## Products already complete for the same inputs and settings are skipped, so reruns and
## `make -j` over many archives are safe; SHARDS=n reduces n parts in turn and merges them.
ARCHIVE  ?=
PIPELINE ?=
SHARDS   ?= 1
OUT      ?= reports/reduced/$(notdir $(ARCHIVE))-$(basename $(notdir $(PIPELINE)))
reduce: build
	@test -n "$(ARCHIVE)" -a -n "$(PIPELINE)" || { echo "usage: make reduce ARCHIVE=dir PIPELINE=file"; exit 2; }
	@if [ "$(SHARDS)" = 1 ]; then \
	  $(CMWS) reduce $(PIPELINE) --input $(ARCHIVE) --out $(OUT); \
	else \
	  for i in $$(seq 1 $(SHARDS)); do \
	    $(CMWS) reduce $(PIPELINE) --input $(ARCHIVE) --shard $$i/$(SHARDS) \
	      --out $(OUT).shards/$$i-of-$(SHARDS) || exit $$?; \
	  done; \
	  $(CMWS) merge $(OUT).shards/*-of-$(SHARDS) --out $(OUT); \
	fi

## A report (report.html, report.md) in every reduction under reports/reduced/.
reports: build
	@for d in reports/reduced/*/; do \
	  [ -f $$d/manifest.json ] && { $(CMWS) report $$d || exit $$?; }; \
	done; true

## Copy layouts, circular against optimised (reports/layouts/; reports/VALIDATION.md reads
## them): `design optimise` of the 6- and 14-mode HMWS and of the 14-mode cMWS with its
## 180-degree APP, its dark hole kept clear (before/after tables in the loop and on the
## sensor, the verdict, both PSFs; the shipped
## *-optimised designs; the cMWS's is not shipped, reports/VALIDATION.md says why), the page
## reports/layouts/index.md gathering the three, and the 15 x 10 convergence maps of the
## 6-mode circular and optimised designs, all signs positive and with the signs of seed 1.
LAYOUT_MAP := --amplitudes 0.1:1.5:15 --gains 0.1:1.0:10 --iterations 20
layouts: build
	$(CMWS) design optimise data/designs/hmws-zernike6.toml --out reports/layouts/z6 \
	  --max-radius-lod 12 --term-clearance-lod 3.5 --restarts 8 --refine-rounds 8
	$(CMWS) design optimise data/designs/hmws-zernike14.toml --out reports/layouts/z14 \
	  --max-radius-lod 20 --term-clearance-lod 2.2 --restarts 4 --refine-rounds 2
	$(CMWS) design optimise data/designs/cmws-zernike14-app180.toml --out reports/layouts/c14 \
	  --max-radius-lod 23 --term-clearance-lod 2.2 --restarts 4 --refine-rounds 1
	{ echo "# Copy layouts: circular against optimised"; \
	  for d in z6 z14 c14; do echo; \
	    sed "s|](psf_|]($$d/psf_|g; s|^## |### |; s|^# |## |" reports/layouts/$$d/comparison.md; \
	  done; } > reports/layouts/index.md
	for d in hmws-zernike6 hmws-zernike6-optimised; do \
	  $(CMWS) convergence-map data/designs/$$d.toml $(LAYOUT_MAP) --out reports/layouts/map-$$d && \
	  $(CMWS) convergence-map data/designs/$$d.toml $(LAYOUT_MAP) --seed 1 \
	    --out reports/layouts/map-$$d-seed1 || exit $$?; \
	done

## The paper's simulated figures 2-6 and an index of paper vs cmws numbers.
paper: build
	$(CMWS) paper --designs data/designs --out $(PAPER)
	@echo "index: $(PAPER)/index.md"

## The loop closed on the science image (`cmws ncpa`): open, closed and oracle runs of 30 s at
## 50 Hz on the ideal, faint and realistic scenarios (the last with the 6- and 14-mode
## Zernike sensors and the Fourier-zone sensor), the dark hole before and after, under
## reports/ncpa/<case>/ (about 3 minutes after the build).
NCPA_CASES := ideal:ncpa-ideal:ncpa-ideal faint:ncpa-faint:ncpa-ideal \
              realistic:ncpa-realistic:ncpa-realistic realistic-14:ncpa-realistic-14:ncpa-realistic-14 \
              realistic-fourier:ncpa-realistic-fourier:ncpa-realistic-fourier
ncpa: build
	@mkdir -p reports/ncpa
	@for c in $(NCPA_CASES); do \
	  out=$${c%%:*}; rest=$${c#*:}; scenario=$${rest%%:*}; pipeline=$${rest#*:}; \
	  $(CMWS) ncpa data/scenarios/$$scenario.toml --pipeline pipelines/$$pipeline.toml \
	    --out reports/ncpa/$$out || exit $$?; \
	done
	@echo "reports: reports/ncpa/{ideal,faint,realistic,realistic-14,realistic-fourier}/report.html"

## The whole test suite (unit, physics and CLI integration tests, the fuzz replay, any
## doc tests, which `--all-targets` leaves out, and the Python package's tests).
test:
	$(CARGO) test --all-targets
	$(CARGO) test --doc
	$(MAKE) python-test
	$(MAKE) readme-check

## The README's first session (the block between its `tour` markers) run as written, with
## the test build's `cmws` (README_BIN: another build's folder) first on PATH, into
## reports/tour/; fails on the first command that does.
README_BIN ?= target/debug
readme-check:
	$(CARGO) build
	rm -rf reports/tour
	awk '/<!-- tour:begin -->/{on=1; next} /<!-- tour:end -->/{on=0} on && !/^```/' README.md \
	  > target/readme-tour.sh
	PATH=$(abspath $(README_BIN)):$$PATH bash -e -x target/readme-tour.sh

## The Python package (python/, `import cmws`), built by maturin into a virtual environment
## the Makefile makes (target/pyenv: maturin, numpy, pytest, mypy, and astropy and pyarrow
## for the tests that read the products back, from PyPI), installed in place; `make
## python-test` runs its pytest suite against the test build's binary and checks the type
## stubs with mypy.
PYENV := target/pyenv
PY    := $(PYENV)/bin/python
PYDEPS := $(PYENV)/.deps-2
$(PYDEPS):
	python3 -m venv $(PYENV)
	$(PYENV)/bin/pip install -q maturin numpy pytest mypy astropy pyarrow
	touch $@

python: $(PYDEPS)
	VIRTUAL_ENV=$(abspath $(PYENV)) $(PYENV)/bin/maturin develop -q -m python/Cargo.toml

python-test: python
	CMWS=$(abspath target/debug/cmws) $(PY) -m pytest -q python/tests
	$(PYENV)/bin/mypy --strict python/tests python/examples

## The fuzzer (tests/fuzz/): each reader (FITS, MCAP, and the pipeline, design and scenario
## TOML readers) for FUZZ_SECONDS, crashes and hangs saved to tests/fuzz/corpus/ (replayed by
## `make test`); FUZZ_READER picks one.
FUZZ_SECONDS ?= 1800
FUZZ_READER  ?=
fuzz:
	$(CARGO) test --test fuzz -- --seconds $(FUZZ_SECONDS) $(if $(FUZZ_READER),--reader $(FUZZ_READER))

## 200 FITS mutants of a focus-scan cube through the release binary, against the clean cube
## (FUZZ_MUTATOR=structural: the second mutator's blocks, frames and shape cards; FUZZ_SEED).
FUZZ_MUTATOR ?=
FUZZ_SEED    ?= 1
fuzz-mutants: build
	$(CARGO) test --release --test fuzz -- --mutants 200 --binary $(CMWS) --seed $(FUZZ_SEED) \
	  $(if $(FUZZ_MUTATOR),--mutator $(FUZZ_MUTATOR))

## A single-node Slurm cluster on this machine (slurm-wlm and munge installed from Debian when
## missing, as root): the focus scan reduced as a job array with the dependent merge, compared
## byte for byte with a single run; the daemons stopped after.
cluster-test: build
	bash pipelines/slurm-cluster-test.sh $(CMWS) reports/cluster-test

bench:
	$(CARGO) bench --bench optics
	$(CARGO) bench --bench reduce
	$(CARGO) bench --bench latency
	$(CARGO) bench --bench science_loop

## Side by side with the peers, whole commands in one run: a 2,000-frame uint16 cube (an
## independent numpy simulation, in COMPARE_DIR) read by cat, reduced by cmws and by astropy +
## photutils, and the 15 x 10 x 20 convergence map by cmws and HCIPy; medians and ratios
## printed (reports/BENCHMARKS.md). Installs the Python packages it needs.
COMPARE_DIR ?= /dev/shm/cmws-compare
## The real-time path on one machine, in two parts. First the rate: the lab scenario (or,
## with STREAM_MODES=14, the 14-mode one) played into a stream at STREAM_HZ for
## STREAM_SECONDS, `cmws stream` reading it and posting the coefficients (reports/stream/:
## latency.png, stream.json). Then the loop (reports/stream-loop/): the bench behind a mirror
## (`simulate --dm`), `cmws stream` and the mirror (`cmws dm`) as three processes, 20
## iterations from 0.5 rad per mode. Streams live in STREAM_SHM (MILK_SHM_DIR).
STREAM_HZ      ?= 1000
STREAM_SECONDS ?= 60
STREAM_MODES   ?= 6
STREAM_SHM     ?= /dev/shm/cmws-streams
STREAM_GAIN    ?= 0.7
ifeq ($(STREAM_MODES),14)
STREAM_SCENARIO := data/scenarios/stream-zernike14.toml
STREAM_PIPELINE := pipelines/stream-zernike14.toml
else
STREAM_SCENARIO := data/scenarios/lab-calibration.toml
STREAM_PIPELINE := pipelines/stream-lab.toml
endif
SHM_ENV := MILK_SHM_DIR=$(STREAM_SHM)
stream-demo: build
	@mkdir -p $(STREAM_SHM) && rm -f $(STREAM_SHM)/cmws-*.im.shm
	$(SHM_ENV) $(CMWS) --no-progress simulate $(STREAM_SCENARIO) \
	  --frames 4 --to shm:cmws-frames --rate $(STREAM_HZ) --seconds $$(( $(STREAM_SECONDS) + 15 )) & \
	  producer=$$!; \
	  until [ -e $(STREAM_SHM)/cmws-frames.im.shm ]; do sleep 0.2; done; \
	  $(SHM_ENV) $(CMWS) --no-progress stream $(STREAM_PIPELINE) \
	    --from shm:cmws-frames --to shm:cmws-modes --out reports/stream \
	    --frames $$(( $(STREAM_HZ) * $(STREAM_SECONDS) )); status=$$?; \
	  kill $$producer 2>/dev/null; wait $$producer 2>/dev/null; exit $$status
	@rm -f $(STREAM_SHM)/cmws-*.im.shm
	$(SHM_ENV) $(CMWS) --no-progress simulate data/scenarios/stream-loop.toml \
	  --to shm:cmws-bench --dm shm:cmws-dm --iterations 20 --out reports/stream-loop & \
	  bench=$$!; \
	  until [ -e $(STREAM_SHM)/cmws-bench.im.shm ]; do sleep 0.2; done; \
	  $(SHM_ENV) $(CMWS) --no-progress stream pipelines/stream-loop.toml --from shm:cmws-bench \
	    --to shm:cmws-loop-modes --frames 20 --out reports/stream-loop-sensor & \
	  sensor=$$!; \
	  $(SHM_ENV) $(CMWS) dm --from shm:cmws-loop-modes --to shm:cmws-dm --gain $(STREAM_GAIN) \
	    --commands 21; status=$$?; \
	  wait $$sensor || status=1; wait $$bench || status=1; exit $$status
	@rm -f $(STREAM_SHM)/cmws-*.im.shm
	@echo "pictures: reports/stream/latency.png, reports/stream-loop/residual.png"

compare: build
	python3 -m pip install --quiet --disable-pip-version-check numpy astropy photutils hcipy
	python3 benches/compare/compare.py --cmws $(CMWS) --dir $(COMPARE_DIR)

lint:
	$(CARGO) fmt --check
	$(CARGO) clippy --all-targets -- -D warnings

clean:
	rm -rf $(DEMO)
