# Firmware example for a Cortex-M4F (QEMU mps2-an386), and the same main.c on the host.
#   make qemu     build, run under QEMU (with a timeout), print the result and the
#                 instructions per mk_control_f32 call
#   make host     build and run main.c natively
#   make report   footprint (.text/.data/.bss at -O2 and -Os), stack per API function,
#                 instructions per control call, controller code linked into the image,
#                 and the worst case of every path
#   make timing   instructions of mk_control_f32 on each of its paths (robust, original and
#                 every error), worst and mean of 1000 random inputs each (timing.c)
# LAW=robust (default): mk_control_f32, the paper's robust law; LAW=extended: mk_ext_step_f32,
# the extended law (docs/extended-law.md), built into build-extended/ by default.
GENERATED ?= ../../generated
include $(GENERATED)/mk_controller.mk

LAW     ?= robust
ifeq ($(LAW),extended)
LAW_FLAGS := -DMK_LAW_EXTENDED
LAW_CODE := mk_ext_
BUILD   ?= build-extended
else ifeq ($(LAW),robust)
LAW_FLAGS :=
LAW_CODE := mk_
else
$(error LAW=$(LAW): must be robust or extended)
endif
BUILD   ?= build
CC      := arm-none-eabi-gcc
SIZE    := arm-none-eabi-size
NM      := arm-none-eabi-nm
QEMU    := qemu-system-arm
TIMEOUT ?= 120
CPU     := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
WARN    := -Wall -Wextra -Werror -Wfloat-conversion -Wdouble-promotion
EXTRA_CFLAGS ?=
CFLAGS  := $(CPU) -O2 $(WARN) -std=c99 $(MK_CONTROLLER_CPPFLAGS) $(EXTRA_CFLAGS)
LDFLAGS := $(CPU) -T mps2_an386.ld --specs=nano.specs --specs=rdimon.specs -Wl,--gc-sections
QEMU_RUN := $(QEMU) -M mps2-an386 -nographic -monitor none -serial none \
            -semihosting-config enable=on,target=native

.PHONY: all qemu host report timing clean
.DELETE_ON_ERROR:
all: $(BUILD)/firmware.elf $(BUILD)/count.elf $(BUILD)/timing.elf

$(BUILD):
	mkdir -p $(BUILD)

# -ffunction-sections: the image links only the API functions it calls (--gc-sections).
# controller_text_linked in the report counts the controller's symbols: mk_ (the plant's
# mk_dynamics_f32 excluded) for LAW=robust, mk_ext_ for LAW=extended (what mk_controller_f32.c
# the image still holds then, such as a sincos, is the plant's).
# controller.o: the paper's laws (mk_controller_f32.c); extended.o: the extended law
# (mk_extended_f32.c), linked in only when LAW=extended calls it.
$(BUILD)/controller.o: $(GENERATED)/mk_controller_f32.c $(GENERATED)/mk_controller.h | $(BUILD)
	$(CC) $(CFLAGS) $(MK_CONTROLLER_OWN_CFLAGS) -ffunction-sections -fstack-usage -c $< -o $@

$(BUILD)/extended.o: $(GENERATED)/mk_extended_f32.c $(GENERATED)/mk_controller.h | $(BUILD)
	$(CC) $(CFLAGS) $(MK_CONTROLLER_OWN_CFLAGS) -ffunction-sections -fstack-usage -c $< -o $@

$(BUILD)/firmware.o: main.c $(GENERATED)/mk_controller.h | $(BUILD)
	$(CC) $(CFLAGS) $(LAW_FLAGS) -c $< -o $@

$(BUILD)/count.o: main.c $(GENERATED)/mk_controller.h | $(BUILD)
	$(CC) $(CFLAGS) $(LAW_FLAGS) -DMK_COUNT_STEPS=20 -c $< -o $@

$(BUILD)/timing.o: timing.c $(GENERATED)/mk_controller.h | $(BUILD)
	$(CC) $(CFLAGS) -c $< -o $@

$(BUILD)/startup.o: startup.c | $(BUILD)
	$(CC) $(CPU) -O2 -Wall -Wextra -Werror -c $< -o $@

$(BUILD)/%.elf: $(BUILD)/%.o $(BUILD)/controller.o $(BUILD)/extended.o $(BUILD)/startup.o \
    mps2_an386.ld
	$(CC) $(LDFLAGS) $(BUILD)/$*.o $(BUILD)/controller.o $(BUILD)/extended.o $(BUILD)/startup.o \
	  -o $@ -lm

# Instructions per mk_control_f32 call: QEMU logs every executed instruction (-singlestep);
# count those between entering mk_marker_begin and entering mk_marker_end, per call.
$(BUILD)/instructions.txt: $(BUILD)/count.elf
	timeout $(TIMEOUT) $(QEMU_RUN) -singlestep -d exec,nochain -D $(BUILD)/exec.log \
	  -kernel $< > /dev/null
	begin=$$($(NM) $< | awk '$$3 == "mk_marker_begin" {print $$1}'); \
	end=$$($(NM) $< | awk '$$3 == "mk_marker_end" {print $$1}'); \
	awk -v b="$$begin" -v e="$$end" ' \
	  /^Trace/ { split($$0, f, "/"); pc = f[2]; \
	    if (pc ~ b "$$") { on = 1; n = 0; next } \
	    if (pc ~ e "$$" && on) { on = 0; calls++; total += n; if (n > worst) worst = n; next } \
	    if (on) n++ } \
	  END { if (!calls) exit 1; \
	    printf "instructions_per_control_step=%d (mean %.1f over %d calls, markers excluded)\n", \
	      worst, total / calls, calls }' $(BUILD)/exec.log > $@
	rm -f $(BUILD)/exec.log

# Every path of the control step: QEMU logs the controller's instructions only (-dfilter: the
# address ranges of the mk_ symbols: API, kernels, sincos, markers), streamed into awk.
$(BUILD)/timing.txt: $(BUILD)/timing.elf timing.awk
	ranges=$$($(NM) -S $< | awk '$$4 ~ /^mk_/ {printf "%s0x%s+0x%s", sep, $$1, $$2; sep = ","}'); \
	timeout $(TIMEOUT) $(QEMU_RUN) -singlestep -d exec,nochain -dfilter "$$ranges" \
	  -kernel $< 2>&1 >/dev/null | awk -f timing.awk > $@

timing: $(BUILD)/timing.txt
	@cat $(BUILD)/timing.txt

qemu: $(BUILD)/firmware.elf $(BUILD)/instructions.txt
	timeout $(TIMEOUT) $(QEMU_RUN) -kernel $(BUILD)/firmware.elf
	cat $(BUILD)/instructions.txt

$(BUILD)/host_main: main.c $(MK_CONTROLLER_SRCS_F32) $(GENERATED)/mk_controller.h | $(BUILD)
	gcc -std=c99 -O2 -Wall -Wextra -Werror $(LAW_FLAGS) $(MK_CONTROLLER_CPPFLAGS) main.c \
	  $(MK_CONTROLLER_SRCS_F32) -o $@ -lm

host: $(BUILD)/host_main
	$(BUILD)/host_main

report: $(BUILD)/controller.o $(BUILD)/extended.o $(BUILD)/instructions.txt \
    $(BUILD)/firmware.elf $(BUILD)/timing.txt
	@for opt in -O2 -Os; do \
	  for part in controller extended; do \
	    $(CC) $(CPU) $$opt $(WARN) $(MK_CONTROLLER_CPPFLAGS) $(MK_CONTROLLER_OWN_CFLAGS) \
	      -c $(GENERATED)/mk_$${part}_f32.c -o $(BUILD)/$$part$$opt.o; \
	    echo "$$part objects at $$opt (bytes):"; $(SIZE) $(BUILD)/$$part$$opt.o; \
	  done; \
	done
	@echo "worst stack per function at -O2 (bytes), from -fstack-usage:"
	@cat $(BUILD)/controller.su $(BUILD)/extended.su
	@$(NM) -S -t d $(BUILD)/firmware.elf | awk '$$3 ~ /^[tT]$$/ && $$4 ~ /^mk_/ \
	  && $$4 ~ /^$(LAW_CODE)/ && $$4 !~ /^mk_(marker|dynamics|kernel_dynamics)/ \
	  { n += $$2; names = names " " $$4 } \
	  END { printf "controller_text_linked=%d bytes (LAW=$(LAW), the plant mk_dynamics_f32 not counted:%s)\n", n, names }'
	@cat $(BUILD)/instructions.txt
	@echo "instructions per mk_control_f32 call on each path (worst of 1000 random inputs):"
	@cat $(BUILD)/timing.txt

clean:
	rm -rf $(BUILD)
