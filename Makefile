# Thin wrapper. `make demo` and `make test` install what is missing (Debian
# packages), configure, build, then run the main job or every test.
BUILD ?= build
JOBS ?= $(shell nproc)
CMAKE_FLAGS ?=

.PHONY: deps configure build demo test bench clean format

deps:
	@./tools/install-deps

configure: deps
	@cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release $(CMAKE_FLAGS) > /dev/null

build: configure
	@cmake --build $(BUILD) -j $(JOBS)

demo: build
	@mkdir -p out/demo
	@./$(BUILD)/rubble sweep run sweeps/demo.json --db out/demo/results.db --jobs 2
	@./$(BUILD)/rubble query --db out/demo/results.db --sweep demo
	@./$(BUILD)/rubble report --db out/demo/results.db --sweep demo --out out/demo/report

test: build
	@cd $(BUILD) && ctest --output-on-failure -j $(JOBS) --timeout 900

bench: build
	@./bench/run

format:
	@clang-format -i engine/*.hpp engine/*.cpp pipeline/*.hpp pipeline/*.cpp tests/*.cpp

clean:
	@rm -rf $(BUILD)
