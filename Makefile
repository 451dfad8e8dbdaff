# cmws: the README's two set-up commands are `make demo` and `make test`.
# Only the Rust toolchain is needed: cfitsio is built from the bundled sources (fitsio-src).

CARGO   ?= cargo
DEMO    ?= reports/demo
DESIGNS := hmws-zernike6 hmws-zernike14 wht-hmws-zernike6
CMWS    := target/release/cmws

.PHONY: demo test bench lint build clean

build:
	$(CARGO) build --release

## The main job on the embedded default: build every shipped design, write its products,
## pictures and defocus response curve under reports/demo/.
demo: build
	@mkdir -p $(DEMO)
	@for d in $(DESIGNS); do \
	  $(CMWS) design build data/designs/$$d.toml --out $(DEMO)/$$d || exit $$?; \
	  $(CMWS) response-curve data/designs/$$d.toml --mode 4 --amplitudes -2:2:81 \
	    --out $(DEMO)/$$d/response_defocus.csv --plot $(DEMO)/$$d/response_defocus.png || exit $$?; \
	done
	@echo "demo products: $(DEMO)/ (open $(DEMO)/hmws-zernike6/psf.png and response_defocus.png)"

## The whole test suite (unit, physics and CLI integration tests).
test:
	$(CARGO) test --all-targets

bench:
	$(CARGO) bench --bench optics

lint:
	$(CARGO) fmt --check
	$(CARGO) clippy --all-targets -- -D warnings

clean:
	rm -rf $(DEMO)
