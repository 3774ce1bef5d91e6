# aligner C runtime: static + shared library, the example program and the timing harness.
#   make -C c            build into c/build/
#   make -C c test       run the API contract checks (test_runtime.c)
#   make -C c check      build with the strict flags at -O0 and -O2 (warnings are errors)
#   make -C c clean
CC ?= cc
GEN := ../generated/c
BUILD ?= build
OPT ?= -O2
# -ffp-contract=off: a * b + c is two roundings, never fused, on every compiler (GCC's
# default in -std=c99 already, not clang's): the Python binding's numbers (aligner.core.cbuild)
CFLAGS_STRICT := -std=c99 -Wall -Wextra -Werror -pedantic -ffp-contract=off
CFLAGS ?=
ALL_CFLAGS := $(CFLAGS_STRICT) $(OPT) -I. -I$(GEN) $(CFLAGS)
LDLIBS := -lm

LIB_SRC := aligner_runtime.c aligner_ins.c aligner_kf.c aligner_kf_cov.c aligner_kf_structure.c aligner_kf_update.c aligner_kf_corr.c aligner_kf_interval.c aligner_kf_run.c $(GEN)/aligner_misalignment.c $(GEN)/aligner_earth.c $(GEN)/aligner_bias_solve.c $(GEN)/aligner_kalman.c
LIB_OBJ := $(BUILD)/aligner_runtime.o $(BUILD)/aligner_ins.o $(BUILD)/aligner_kf.o $(BUILD)/aligner_kf_cov.o \
           $(BUILD)/aligner_kf_structure.o $(BUILD)/aligner_kf_update.o $(BUILD)/aligner_kf_corr.o $(BUILD)/aligner_kf_interval.o $(BUILD)/aligner_kf_run.o $(BUILD)/aligner_misalignment.o $(BUILD)/aligner_earth.o $(BUILD)/aligner_bias_solve.o $(BUILD)/aligner_kalman.o
PIC_OBJ := $(LIB_OBJ:.o=.pic.o)
HDRS := aligner_runtime.h aligner_ins.h aligner_kf.h aligner_kf_internal.h $(GEN)/aligner_misalignment.h $(GEN)/aligner_earth.h $(GEN)/aligner_bias_solve.h $(GEN)/aligner_kalman.h $(GEN)/aligner_kalman_state.h

.PHONY: all check clean test

all: $(BUILD)/libaligner_runtime.a $(BUILD)/libaligner_runtime.so $(BUILD)/aligner_stream $(BUILD)/bench_runtime \
     $(BUILD)/test_runtime $(BUILD)/aligner_rank.o $(BUILD)/aligner_diagnostics.o $(BUILD)/aligner_batch_ins.o $(BUILD)/aligner_batch_body.o \
     $(BUILD)/aligner_filter_steps.o $(BUILD)/aligner_kalman_segments.o $(BUILD)/aligner_batch_solve.o $(BUILD)/aligner_glitch_scores.o \
     $(BUILD)/aligner_glitch_level.o \
     $(BUILD)/aligner_midpoints.o $(BUILD)/aligner_csv_floats.o

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/%.o: %.c $(HDRS) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@
$(BUILD)/%.o: $(GEN)/%.c $(HDRS) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@
$(BUILD)/%.pic.o: %.c $(HDRS) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -fPIC -c $< -o $@
$(BUILD)/%.pic.o: $(GEN)/%.c $(HDRS) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -fPIC -c $< -o $@

$(BUILD)/libaligner_runtime.a: $(LIB_OBJ)
	rm -f $@
	ar rcs $@ $^

$(BUILD)/libaligner_runtime.so: $(PIC_OBJ)
	$(CC) -shared -o $@ $^ $(LDLIBS)

# the glitch screen's running order statistics (not part of the runtime library:
# aligner/records/running_ranks.py builds it alone); compiled here for the strict check
$(BUILD)/aligner_rank.o: aligner_rank.c aligner_rank.h | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@

# the glitch screen's arithmetic around its ranks (built with aligner_rank.c into the same
# library by aligner/records/running_ranks.py); compiled here for the strict check
$(BUILD)/aligner_glitch_scores.o: aligner_glitch_scores.c aligner_glitch_scores.h | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@
$(BUILD)/aligner_glitch_level.o: aligner_glitch_level.c aligner_glitch_level.h aligner_glitch_scores.h aligner_rank.h | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@

# the CSV reader's numbers in one pass (not part of the runtime library:
# aligner/io/csv_floats.py builds it alone); compiled here for the strict check
$(BUILD)/aligner_csv_floats.o: aligner_csv_floats.c aligner_csv_floats.h | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@

# the result's diagnostics' loops (not part of the runtime library either:
# aligner/diagnostics/compiled.py builds it alone); compiled here for the strict check
$(BUILD)/aligner_diagnostics.o: aligner_diagnostics.c aligner_diagnostics.h | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@

# the batch strapdown's kernels (not part of the runtime library: aligner/core/ins_kernel.py
# builds them alone); compiled here for the strict check
$(BUILD)/aligner_batch_ins.o: aligner_batch_ins.c aligner_batch_ins.h aligner_batch_internal.h $(GEN)/aligner_earth.h | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@
$(BUILD)/aligner_batch_body.o: aligner_batch_body.c aligner_batch_ins.h aligner_batch_internal.h | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@

# the master attitude at the step midpoints (built with aligner_batch_ins.c into the same
# library by aligner/core/ins_kernel.py); compiled here for the strict check
$(BUILD)/aligner_midpoints.o: aligner_midpoints.c aligner_midpoints.h | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@

# the differential method's generated per-epoch functions over arrays (not part of the
# runtime library: aligner/core/generated_kernels.py builds them alone, with the generated
# bias solve and misalignment); compiled here for the strict check
$(BUILD)/aligner_batch_solve.o: aligner_batch_solve.c aligner_batch_solve.h $(HDRS) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@

# the Python Kalman filter's compiled step loop (aligner/estimators/kalman/steps.py builds
# it alone, with the generated model); compiled here for the strict check
$(BUILD)/aligner_filter_steps.o: aligner_filter_steps.c aligner_filter_steps.h $(HDRS) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@

# the Python Kalman filter's feedback segments in one call (aligner/estimators/kalman/segment_runs.py
# builds it with the step loop, the generated model and the batch strapdown); compiled here
# for the strict check
$(BUILD)/aligner_kalman_segments.o: aligner_kalman_segments.c aligner_kalman_segments.h aligner_filter_steps.h \
                                    aligner_batch_ins.h $(HDRS) | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@

$(BUILD)/csv_io.o: csv_io.c csv_io.h | $(BUILD)
	$(CC) $(ALL_CFLAGS) -c $< -o $@

$(BUILD)/aligner_stream: aligner_stream.c $(BUILD)/csv_io.o $(BUILD)/libaligner_runtime.a
	$(CC) $(ALL_CFLAGS) -o $@ aligner_stream.c $(BUILD)/csv_io.o $(BUILD)/libaligner_runtime.a $(LDLIBS)

$(BUILD)/bench_runtime: bench_runtime.c $(BUILD)/csv_io.o $(BUILD)/libaligner_runtime.a
	$(CC) $(ALL_CFLAGS) -o $@ bench_runtime.c $(BUILD)/csv_io.o $(BUILD)/libaligner_runtime.a $(LDLIBS)

$(BUILD)/test_runtime: test_runtime.c $(BUILD)/libaligner_runtime.a
	$(CC) $(ALL_CFLAGS) -o $@ test_runtime.c $(BUILD)/libaligner_runtime.a $(LDLIBS)

## the API contract checks
test: $(BUILD)/test_runtime
	$(BUILD)/test_runtime

## the strict flags at -O0 and at -O2, in scratch build directories
check:
	$(MAKE) BUILD=$(BUILD)/check-O0 OPT=-O0 all
	$(MAKE) BUILD=$(BUILD)/check-O2 OPT=-O2 all

clean:
	rm -rf $(BUILD)
