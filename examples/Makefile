# A studio pipeline over many takes: one target per stage per take, so that `make -j4` runs
# takes in parallel and a re-run redoes only what is missing or out of date.
#
#   make -C examples TAKES="/studio/session1/take01 /studio/session1/take02" -j4
#   make -C examples                      # every folder under examples/ that has frames/
#
# A take needs frames/ (or videos/), background/ and a calibration in the take or a parent folder.
# Set SCAPECAP to the tool (default: the repository's virtual environment) and the options below;
# FIT_FLAGS goes to every fit as it is (e.g. FIT_FLAGS=--full-finish).

SCAPECAP ?= $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/../.venv/bin/scapecap)
TAKES ?= $(patsubst %/frames,%,$(wildcard $(abspath $(dir $(lastword $(MAKEFILE_LIST))))/*/frames))
VIEWS ?= 4
EVALUATIONS ?= 1250
SEED ?= 0
JOBS_PER_TAKE ?= 1
FIT_FLAGS ?=

MASKS := $(addsuffix /masks/summary.json,$(TAKES))
TRACKS := $(addsuffix /track/cylinders.json,$(TAKES))
FITS := $(addsuffix /out/summary.json,$(TAKES))
MEASURES := $(addsuffix /out/measurements.json,$(TAKES))
EXPORTS := $(addsuffix /out/export/sequence.glb,$(TAKES))

.PHONY: all masks track fit measure export
.SECONDEXPANSION:

all: $(EXPORTS)
masks: $(MASKS)
track: $(TRACKS)
fit: $(FITS)
measure: $(MEASURES)
export: $(EXPORTS)

%/masks/summary.json: $$(wildcard $$*/frames/*/*) $$(wildcard $$*/videos/*) $$(wildcard $$*/background/*)
	$(SCAPECAP) subtract-background $* --jobs $(JOBS_PER_TAKE) --force

%/track/cylinders.json: %/masks/summary.json
	$(SCAPECAP) track-cylinders $* --seed $(SEED) --jobs $(JOBS_PER_TAKE) --force

%/out/summary.json: %/track/cylinders.json
	$(SCAPECAP) fit $* --views $(VIEWS) --evaluations $(EVALUATIONS) --seed $(SEED) --jobs $(JOBS_PER_TAKE) --force $(FIT_FLAGS)

%/out/measurements.json: %/out/summary.json
	$(SCAPECAP) measure $*/out --tpose

%/out/export/sequence.glb: %/out/measurements.json
	$(SCAPECAP) export $*/out --format glb --format bvh --format ply --format csv
