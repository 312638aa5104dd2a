# Thin wrapper. `make demo` and `make test` install what is missing (Debian
# packages), configure, build, then run the main job or every test.
BUILD ?= build
JOBS ?= $(shell nproc)
CMAKE_FLAGS ?=

.PHONY: deps configure build demo study test bench fuzz clean format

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

# The study (docs/study.md): both sweeps, every point on three packings, as one queue on
# every core; resumable (run it again after a crash or a stop); then the report.
STUDY ?= out/study
STUDY_SWEEPS = sweeps/core_size.json sweeps/core_strength.json
study: build
	@mkdir -p $(STUDY)
	@./$(BUILD)/rubble sweep plan $(STUDY_SWEEPS) --brief --jobs $(JOBS)
	@./$(BUILD)/rubble sweep run $(STUDY_SWEEPS) --db $(STUDY)/study.db --jobs $(JOBS) --threads 1
	@./$(BUILD)/rubble query --db $(STUDY)/study.db --sweep core_size --stats
	@./$(BUILD)/rubble query --db $(STUDY)/study.db --sweep core_strength --stats
	@./$(BUILD)/rubble report --db $(STUDY)/study.db --out $(STUDY)/report

test: build
	@cd $(BUILD) && ctest --output-on-failure -j $(JOBS) --timeout 900

bench: build
	@./bench/run

# The libFuzzer targets (fuzz/README.md): clang with AddressSanitizer and UBSan in their own
# build directory, then each target run for FUZZ_SECONDS on a copy of its committed corpus
# (bench/fuzz/README.md has the long run). `make test` replays the corpus in any build.
FUZZ_BUILD ?= build-fuzz
FUZZ_SECONDS ?= 30
fuzz: deps
	@CC=clang CXX=clang++ cmake -S . -B $(FUZZ_BUILD) -DCMAKE_BUILD_TYPE=Release -DRUBBLE_FUZZ=ON $(CMAKE_FLAGS) > /dev/null
	@cmake --build $(FUZZ_BUILD) -j $(JOBS) --target fuzz
	@./fuzz/run $(FUZZ_BUILD) $(FUZZ_SECONDS)

format:
	@clang-format -i engine/*.hpp engine/*.cpp pipeline/*/*.hpp pipeline/*/*.cpp db/*.hpp db/*.cpp tests/*.cpp

clean:
	@rm -rf $(BUILD)
