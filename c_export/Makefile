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
#   make pil             build/cm4f/pil.elf, build/cm0/pil.elf: the cm4f/cm0 library objects, whole, plus the
#                        test shim, linked at fixed addresses for the emulator (ddtrack.codegen.cbuild.pil)
#   make check-gen       the headers in GEN are one set (their DDT_GEN_SET hashes agree); every build checks it
#   make clean
#
# GEN is the folder of the generated headers (`ddtrack codegen --out DIR`), BUILD the output folder.
# TRACKER_LUT=0 builds ddt_tracker without the FLC LUT path (DDT_CTL_FLC_LUT then gives FAULT).
# Every build folder keeps a flags stamp (.flags): a change of compiler, flags, PROBE, SANITIZE or
# TRACKER_LUT rewrites it and rebuilds what depends on it; the generated headers are prerequisites.

GEN      ?= generated
BUILD    ?= build
SANITIZE ?=
TRACKER_LUT ?= 1
HOST_CC  ?= gcc
ARM_PREFIX ?= arm-none-eabi-
ARM_CC   := $(ARM_PREFIX)gcc
ARM_AR   := $(ARM_PREFIX)ar
ARM_SIZE := $(ARM_PREFIX)size
ARM_NM   := $(ARM_PREFIX)nm
ARM_OBJDUMP := $(ARM_PREFIX)objdump

CAN_SRCS := can/ddtrack_can.c can/ddtrack_e2e.c
SRCS     := src/ddt_refgen.c src/ddt_lqr.c src/ddt_pid.c src/ddt_flc.c src/ddt_lqi.c src/ddt_lqg.c src/ddt_outer.c src/ddt_tracker.c src/ddt_params_id.c
HDRS     := $(wildcard include/*.h) $(GEN)/ddtrack_fixed_params.h $(GEN)/ddtrack_flc_tables.h $(GEN)/ddtrack_sin_table.h
WARN     := -std=c99 -Wall -Wextra -Werror -pedantic
# What MCU projects commonly add; the firmware is clean under it (the test shim is built with WARN only).
FW_WARN  := $(WARN) -Wconversion -Wsign-conversion -Wshadow -Wstrict-prototypes -Wmissing-prototypes -Wundef \
            -Wdouble-promotion -Wcast-qual
INC      := -Iinclude -I$(GEN) -DDDT_TRACKER_FLC_LUT=$(TRACKER_LUT)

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

.PHONY: all host host-test cm4f cm0 pil size check-symbols check-gen clean FORCE
all: host cm4f cm0

# $(1): stamp file, $(2): the flags it records. Rewritten only when they change.
define flags_stamp
$(1): FORCE
	@mkdir -p $$(@D); echo '$(2)' | cmp -s - $$@ || echo '$(2)' > $$@
endef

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
$(eval $(call flags_stamp,$(BUILD)/host/.flags,$(HOST_CC) $(HOST_CFLAGS)))
$(BUILD)/host/libddtrack.so: $(SRCS) $(HDRS) $(BUILD)/host/.flags | check-gen
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_CFLAGS) -shared -o $@ $(SRCS)

host-test: $(BUILD)/host-test/libddtrack_test.so
$(eval $(call flags_stamp,$(BUILD)/host-test/.flags,$(HOST_CC) $(HOST_TEST_CFLAGS)))
$(BUILD)/host-test/libddtrack_test.so: $(SRCS) $(HDRS) test/ddt_test_shim.c $(BUILD)/host-test/.flags | check-gen
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_TEST_CFLAGS) -shared -o $@ $(SRCS) test/ddt_test_shim.c

# ---- Cortex-M --------------------------------------------------------------------------------------
define arm_target
# $(1): name, $(2): CPU flags
$(1): $$(BUILD)/$(1)/libddtrack.a
$$(eval $$(call flags_stamp,$$(BUILD)/$(1)/.flags,$$(ARM_CC) $(2) $$(ARM_CFLAGS)))
$$(eval $$(call flags_stamp,$$(BUILD)/$(1)/.size_flags,$$(SIZE_DEFS) $$(ARM_LDFLAGS)))
$$(BUILD)/$(1)/obj/%.o: src/%.c $$(HDRS) $$(BUILD)/$(1)/.flags | check-gen
	@mkdir -p $$(@D)
	$$(ARM_CC) $(2) $$(ARM_CFLAGS) -c -o $$@ $$<
$$(BUILD)/$(1)/can/%.o: can/%.c $$(wildcard can/*.h) $$(BUILD)/$(1)/.flags
	@mkdir -p $$(@D)
	$$(ARM_CC) $(2) $$(ARM_CFLAGS) -Ican -c -o $$@ $$<
$$(BUILD)/$(1)/libddtrack.a: $$(patsubst src/%.c,$$(BUILD)/$(1)/obj/%.o,$$(SRCS))
	@rm -f $$@
	$$(ARM_AR) rcs $$@ $$^
$$(BUILD)/$(1)/size_%.elf: test/size_main.c $$(BUILD)/$(1)/libddtrack.a $$(BUILD)/$(1)/.size_flags
	$$(ARM_CC) $(2) $$(ARM_CFLAGS) -DDDT_SIZE_$$(shell echo $$* | tr a-z A-Z) $$(SIZE_DEFS) $$(ARM_LDFLAGS) \
		-Wl,-Map,$$(@:.elf=.map) -o $$@ $$< $$(BUILD)/$(1)/libddtrack.a -lgcc
endef
$(eval $(call arm_target,cm4f,$(CM4F_CPU)))
$(eval $(call arm_target,cm0,$(CM0_CPU)))

# ---- processor in the loop (unicorn) -------------------------------------------------------------
# The same library the cm4f/cm0 targets build, linked whole (no --gc-sections: every step function
# stays callable) with the test shim (struct layouts, helpers), no start files, code from 0x1000
# (flash), data at 0x20000000 (RAM). The emulator loads the PT_LOAD segments and calls the functions.
PIL_LDFLAGS := -nostdlib -nostartfiles -Wl,-e,ddt_tracker_step -Wl,-Ttext=0x1000 -Wl,-Tdata=0x20000000
define pil_target
$$(BUILD)/$(1)/test/ddt_test_shim.o: test/ddt_test_shim.c $$(HDRS) $$(BUILD)/$(1)/.flags
	@mkdir -p $$(@D)
	$$(ARM_CC) $(2) $$(WARN) $$(INC) -Os -c -o $$@ $$<
$$(BUILD)/$(1)/pil.elf: $$(BUILD)/$(1)/libddtrack.a $$(BUILD)/$(1)/test/ddt_test_shim.o
	$$(ARM_CC) $(2) $$(PIL_LDFLAGS) -Wl,-Map,$$(@:.elf=.map) -o $$@ $$(BUILD)/$(1)/test/ddt_test_shim.o \
		-Wl,--whole-archive $$(BUILD)/$(1)/libddtrack.a -Wl,--no-whole-archive -lgcc
endef
$(eval $(call pil_target,cm4f,$(CM4F_CPU)))
$(eval $(call pil_target,cm0,$(CM0_CPU)))
pil: $(BUILD)/cm4f/pil.elf $(BUILD)/cm0/pil.elf

ELFS := $(foreach t,cm4f cm0,$(foreach p,$(SIZE_PROGS),$(BUILD)/$(t)/size_$(p).elf))
CAN_OBJS := $(foreach t,cm4f cm0,$(patsubst can/%.c,$(BUILD)/$(t)/can/%.o,$(CAN_SRCS)))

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

check-symbols: $(ELFS) $(CAN_OBJS)
	@fail=0; for o in $(CAN_OBJS); do \
	  bad=$$($(ARM_NM) -u $$o | awk '{print $$NF}' | grep -E '^(__aeabi_[fd][a-z0-9]+|__aeabi_[a-z0-9]*2[fd]|__aeabi_[fd]2[a-z0-9]*|__[a-z]+[sd]f[0-9]?|__[a-z]+[sd]f[a-z0-9]*|[a-z]*round[f]?|nearbyint|isnan)$$' | tr '\n' ' '); \
	  if [ -n "$$bad" ]; then echo "$$o (CAN) references floating-point helpers: $$bad"; fail=1; fi; \
	  if grep -qwE 'double|float' $(CAN_SRCS) can/ddtrack_can.h can/ddtrack_e2e.h; then echo "CAN sources mention double/float"; fail=1; fi; \
	done; \
	for o in $(filter $(BUILD)/cm4f/%,$(CAN_OBJS)); do \
	  fpu=$$($(ARM_OBJDUMP) -d $$o | grep -E '^\s+[0-9a-f]+:\s+([0-9a-f]{4} ?){1,2}\s+v[a-z0-9.]+\s' | head -3); \
	  if [ -n "$$fpu" ]; then echo "$$o (CAN) uses the FPU:"; echo "$$fpu"; fail=1; fi; \
	done; \
	for e in $(ELFS); do \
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
	echo "check-symbols: OK ($(words $(ELFS)) programs, no libc, no heap, no stdio, no soft float, no FPU instruction, no static RAM; CAN objects ($(words $(CAN_OBJS))): no float, no double, no soft-float helper, no FPU instruction)"; \
	for t in cm4f cm0; do \
	  echo "$$t: libgcc integer helpers linked: $$($(ARM_NM) $(BUILD)/$$t/size_all.elf | awk '$$2 ~ /^[Tt]$$/ && $$3 ~ /^__/ {print $$3}' | sort | tr '\n' ' ')"; \
	done

clean:
	rm -rf $(BUILD)

# make print-FW_WARN: a variable's value (the tests read the warning flags from here)
print-%:
	@echo '$($*)'
