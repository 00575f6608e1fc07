# The README's commands. `make demo` and `make test` set up first when needed.
SHELL := /bin/bash
ROOT := $(abspath .)
STAMP := ros2_ws/install/.setup-stamp
SOURCES := $(shell find src ros2_ws/fallback -name package.xml -o -name setup.py -o -name CMakeLists.txt -o -name '*.msg' -o -name '*.srv' 2>/dev/null)

.PHONY: setup demo demo-exo test test-robust lint bench atalante-library amber-library clean

$(STAMP): ros2_ws/requirements.txt ros2_ws/bootstrap.sh ros2_ws/fix_wheels.py $(SOURCES)
	bash ros2_ws/bootstrap.sh
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	bash ros2_ws/demo.sh $(if $(FOXGLOVE),--foxglove $(FOXGLOVE))

# the same stack on the simulated Atalante exoskeleton (empty; add SUBJECT=1.75,70 for a wearer)
demo-exo: $(STAMP)
	bash ros2_ws/demo.sh --robot atalante --steps 10 --out out/demo_exo $(if $(SUBJECT),--subject $(SUBJECT))

test: $(STAMP)
	bash ros2_ws/run_tests.sh

# machine dependence: the numerical tests under another BLAS kernel type, the system tests under load (long)
test-robust: $(STAMP)
	bash ros2_ws/run_tests_robust.sh

lint: $(STAMP)
	source ros2_ws/env.sh && ruff check src tests benchmarks ros2_ws

bench: $(STAMP)
	bash ros2_ws/run_benchmarks.sh

# rebuild the shipped Atalante gait library (after a change of the NLP; tens of minutes on 2 cores)
atalante-library: $(STAMP)
	source ros2_ws/env.sh && python -m hzd_core.atalante.library build

# rebuild the shipped AMBER-3M gait library (after a change of the NLP; about 15 s)
amber-library: $(STAMP)
	source ros2_ws/env.sh && python -m hzd_core.planar.library build

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log
