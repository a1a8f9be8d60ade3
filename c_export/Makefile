# ddtrack C firmware (fixed point): host shared library, Cortex-M static libraries, size and
# symbol checks. Run from anywhere: make -C c_export [target].
#
#   make                 host + cm4f + cm0 libraries
#   make host            build/host/libddtrack.so (gcc, -O2, the committed headers)
#   make cm4f cm0        build/cm4f/libddtrack.a, build/cm0/libddtrack.a (arm-none-eabi-gcc, -Os)
#   make size            flash / RAM / stack per controller on both cores (arm-none-eabi-size)
#   make check-symbols   no malloc/free/printf, no C library at all, no soft-float helper, no FPU instruction
#                        (PROBE=float adds one float operation to the size programs: it must then fail)
#   make host-test       build/host-test/libddtrack_test.so: firmware + test shim, SANITIZE=... (the tests)
#   make check-gen       the headers in GEN are one set (their DDT_GEN_SET hashes agree); every build checks it
#   make clean
#
# GEN is the folder of the generated headers (`ddtrack codegen --out DIR`), BUILD the output folder.

GEN      ?= generated
BUILD    ?= build
SANITIZE ?=
HOST_CC  ?= gcc
ARM_PREFIX ?= arm-none-eabi-
ARM_CC   := $(ARM_PREFIX)gcc
ARM_AR   := $(ARM_PREFIX)ar
ARM_SIZE := $(ARM_PREFIX)size
ARM_NM   := $(ARM_PREFIX)nm
ARM_OBJDUMP := $(ARM_PREFIX)objdump

SRCS     := src/ddt_refgen.c src/ddt_lqr.c src/ddt_pid.c src/ddt_flc.c src/ddt_lqi.c src/ddt_outer.c src/ddt_tracker.c src/ddt_params_id.c
HDRS     := $(wildcard include/*.h) $(GEN)/ddtrack_fixed_params.h $(GEN)/ddtrack_flc_tables.h $(GEN)/ddtrack_sin_table.h
WARN     := -std=c99 -Wall -Wextra -Werror -pedantic
# What MCU projects commonly add; the firmware is clean under it (the test shim is built with WARN only).
FW_WARN  := $(WARN) -Wconversion -Wsign-conversion -Wshadow -Wstrict-prototypes -Wmissing-prototypes -Wundef \
            -Wdouble-promotion -Wcast-qual
INC      := -Iinclude -I$(GEN)

HOST_CFLAGS := $(FW_WARN) $(INC) -O2 -fPIC
ifneq ($(strip $(SANITIZE)),)
HOST_TEST_CFLAGS := $(WARN) $(INC) -O1 -g -fPIC -fno-omit-frame-pointer -fsanitize=$(SANITIZE) -fno-sanitize-recover=all
else
HOST_TEST_CFLAGS := $(WARN) $(INC) -O2 -fPIC -g
endif

CM4F_CPU := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
CM0_CPU  := -mcpu=cortex-m0 -mthumb -mfloat-abi=soft
ARM_CFLAGS := $(FW_WARN) $(INC) -Os -ffunction-sections -fdata-sections -fstack-usage -fcallgraph-info=su
# No C library and no start files: anything the firmware needed from libc would fail to link.
ARM_LDFLAGS := -nostdlib -nostartfiles -Wl,--gc-sections -Wl,-e,_start
SIZE_PROGS := none refgen lqr pid flc_exact flc_lut lqi outer tracker all
# PROBE=float: the size programs do one float operation (to show that check-symbols fails then).
SIZE_DEFS := $(if $(filter float,$(PROBE)),-DDDT_SIZE_FLOAT_PROBE)

# Symbols the fixed-point build must not link: heap, stdio, and every soft-float helper
# (AEABI single/double: __aeabi_f*, __aeabi_d*, __aeabi_[ui]2[fd], __aeabi_l2f...; GCC's __*sf*/__*df*).
FORBIDDEN := '^(malloc|calloc|realloc|free|_?printf|puts|putchar|sprintf|snprintf|memset|memcpy|memmove|_sbrk|__aeabi_[fd][a-z0-9]+|__aeabi_[a-z0-9]*2[fd]|__aeabi_[fd]2[a-z0-9]*|__[a-z]+[sd]f[0-9]?|__[a-z]+[sd]f[a-z0-9]*)$$'

.PHONY: all host host-test cm4f cm0 size check-symbols check-gen clean
all: host cm4f cm0

# ---- the generated headers are one set ---------------------------------------------------------
# `ddtrack codegen` stamps every header with the hash of its whole set (DDT_GEN_SET); a folder that
# mixes headers of two runs (an interrupted or hand-copied update) is refused before anything builds.
check-gen:
	@set -e; hs=$$(for f in $(GEN)/ddtrack_*.h; do \
	  h=$$(sed -n 's/^#define DDT_GEN_SET \(0x[0-9a-f]*\)$$/\1/p' "$$f"); \
	  [ -n "$$h" ] || { echo "$$f: no header-set hash; run ddtrack codegen --out $(GEN)" >&2; exit 1; }; \
	  echo "$$h"; done | sort -u); \
	[ "$$(echo "$$hs" | wc -l)" -eq 1 ] || { echo "$(GEN): headers from different ddtrack codegen runs" \
	  "($$(echo $$hs)); run ddtrack codegen --out $(GEN) again" >&2; exit 1; }

# ---- host ----------------------------------------------------------------------------------------
host: $(BUILD)/host/libddtrack.so
$(BUILD)/host/libddtrack.so: $(SRCS) $(HDRS) | check-gen
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_CFLAGS) -shared -o $@ $(SRCS)

host-test: $(BUILD)/host-test/libddtrack_test.so
$(BUILD)/host-test/libddtrack_test.so: $(SRCS) $(HDRS) test/ddt_test_shim.c | check-gen
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_TEST_CFLAGS) -shared -o $@ $(SRCS) test/ddt_test_shim.c

# ---- Cortex-M --------------------------------------------------------------------------------------
define arm_target
# $(1): name, $(2): CPU flags
$(1): $$(BUILD)/$(1)/libddtrack.a
$$(BUILD)/$(1)/obj/%.o: src/%.c $$(HDRS) | check-gen
	@mkdir -p $$(@D)
	$$(ARM_CC) $(2) $$(ARM_CFLAGS) -c -o $$@ $$<
$$(BUILD)/$(1)/libddtrack.a: $$(patsubst src/%.c,$$(BUILD)/$(1)/obj/%.o,$$(SRCS))
	@rm -f $$@
	$$(ARM_AR) rcs $$@ $$^
$$(BUILD)/$(1)/size_%.elf: test/size_main.c $$(BUILD)/$(1)/libddtrack.a
	$$(ARM_CC) $(2) $$(ARM_CFLAGS) -DDDT_SIZE_$$(shell echo $$* | tr a-z A-Z) $$(SIZE_DEFS) $$(ARM_LDFLAGS) \
		-Wl,-Map,$$(@:.elf=.map) -o $$@ $$< $$(BUILD)/$(1)/libddtrack.a -lgcc
endef
$(eval $(call arm_target,cm4f,$(CM4F_CPU)))
$(eval $(call arm_target,cm0,$(CM0_CPU)))

ELFS := $(foreach t,cm4f cm0,$(foreach p,$(SIZE_PROGS),$(BUILD)/$(t)/size_$(p).elf))

# flash: text + data over the baseline program (size_none); state: the caller-owned structs
# (nm -S of the program's static state objects; the library itself has no .data/.bss);
# stack: the deepest path of the step through firmware frames (gcc -fcallgraph-info=su;
# "+": plus a libgcc helper's frame).
size: $(ELFS)
	@for t in cm4f cm0; do \
	  echo "== $$t: bytes (arm-none-eabi-size -B, -Os, --gc-sections, over the baseline program)"; \
	  printf '%-10s %8s %8s %8s\n' program flash state stack; \
	  base=$$($(ARM_SIZE) -B $(BUILD)/$$t/size_none.elf | awk 'NR==2 {print $$1+$$2}'); \
	  for p in $(filter-out none,$(SIZE_PROGS)); do \
	    flash=$$($(ARM_SIZE) -B $(BUILD)/$$t/size_$$p.elf | awk -v b=$$base 'NR==2 {print $$1+$$2-b}'); \
	    ram=$$($(ARM_NM) -S -t d $(BUILD)/$$t/size_$$p.elf | awk '$$3 ~ /^[bBdD]$$/ && $$4 ~ /^(refgen|lqr|pid|flc|lqi|pose_est|pose_law|tracker)$$/ {s += $$2} END {print s+0}'); \
	    stack=$$(awk -v p=$$p -f test/stack.awk $(BUILD)/$$t/obj/*.ci); \
	    printf '%-10s %8d %8d %8s\n' $$p $$flash $$ram $$stack; \
	  done; \
	done

check-symbols: $(ELFS)
	@fail=0; for e in $(ELFS); do \
	  bad=$$($(ARM_NM) $$e | awk '{print $$NF}' | grep -E $(FORBIDDEN) | tr '\n' ' '); \
	  if [ -n "$$bad" ]; then echo "$$e links forbidden symbols: $$bad"; fail=1; fi; \
	done; \
	for e in $(filter $(BUILD)/cm4f/%,$(ELFS)); do \
	  fpu=$$($(ARM_OBJDUMP) -d $$e | grep -E '^\s+[0-9a-f]+:\s+([0-9a-f]{4} ?){1,2}\s+v[a-z0-9.]+\s' | head -3); \
	  if [ -n "$$fpu" ]; then echo "$$e uses the FPU:"; echo "$$fpu"; fail=1; fi; \
	done; \
	for t in cm4f cm0; do \
	  st=$$($(ARM_SIZE) -B $(BUILD)/$$t/obj/*.o | awk 'NR>1 {s += $$2 + $$3} END {print s+0}'); \
	  if [ "$$st" != 0 ]; then echo "$$t: the firmware objects have $$st bytes of .data/.bss"; fail=1; fi; \
	done; \
	if [ $$fail -ne 0 ]; then exit 1; fi; \
	echo "check-symbols: OK ($(words $(ELFS)) programs, no libc, no heap, no stdio, no soft float, no FPU instruction, no static RAM)"; \
	for t in cm4f cm0; do \
	  echo "$$t: libgcc integer helpers linked: $$($(ARM_NM) $(BUILD)/$$t/size_all.elf | awk '$$2 ~ /^[Tt]$$/ && $$3 ~ /^__/ {print $$3}' | sort | tr '\n' ' ')"; \
	done

clean:
	rm -rf $(BUILD)
