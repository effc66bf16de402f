# Builds `run`, the closed-loop simulation of an exported controller (docs/embedded.md):
#
#     oism export CTRL.json --c DIR
#     make -C examples/c CONTROLLER_DIR=DIR
#     examples/c/run T            # one line per sample: t u_1 ... u_m
#
# `run` links run.c and DIR's .c files against the oism-ffi staticlib (cargo, release profile).
# OUT overrides where `run` is written (the tests build into a temporary folder).
ROOT := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/../..)
CARGO ?= cargo
CARGO_TARGET_DIR ?= $(ROOT)/target
LIB := $(CARGO_TARGET_DIR)/release/liboism_ffi.a
OUT ?= run
# -ffp-contract=off: no fused multiply-adds, so the plant simulation rounds as oism's does.
CFLAGS ?= -O2 -std=c99 -Wall -Wextra -Werror -ffp-contract=off
# What the Rust standard library of a staticlib needs from the C side on Linux.
LDLIBS ?= -lm -lpthread -ldl

ifeq ($(CONTROLLER_DIR),)
$(error set CONTROLLER_DIR to a folder written by `oism export CTRL.json --c DIR`)
endif

SOURCES := $(wildcard $(CONTROLLER_DIR)/*.c)

.PHONY: all ffi clean
all: $(OUT)

ffi:
	$(CARGO) build --release --quiet -p oism-ffi --manifest-path $(ROOT)/Cargo.toml

$(OUT): run.c $(SOURCES) $(wildcard $(CONTROLLER_DIR)/*.h) $(ROOT)/crates/oism-ffi/include/oism.h ffi
	$(CC) $(CFLAGS) -I$(ROOT)/crates/oism-ffi/include -I$(CONTROLLER_DIR) -o $@ run.c $(SOURCES) $(LIB) $(LDLIBS)

clean:
	rm -f run
