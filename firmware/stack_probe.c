/*
 * stack_probe.c - stack high-water mark of one generated controller's _step()
 * on the Cortex-M4F target (QEMU mps2-an386), newlib's libm included.
 *
 * Not part of the generated library. Built by firmware/target.py with
 *     -DPROBE_NAME=<name> -DPROBE_HEADER="<name>.h" -DPROBE_SCALE=<output span>
 * and, for a MIMO controller (vector y_meas and y_ref), -DPROBE_NY=<p>,
 * and linked with <name>.o, firmware/startup.c and firmware/link.ld.
 *
 * The static figure of the report comes from -fstack-usage (.su) and the call
 * graph (-fcallgraph-info=su) of the controller object; this probe measures
 * the real depth, libm leaves (fminf, fmaxf; soft-double helpers in double) included, by painting
 * the stack below the caller's frame, calling _step() on a sweep of inputs
 * (valid, saturating, non-finite) and finding the deepest overwritten word.
 *
 * Output (semihosting stdout):
 *     # stack <bytes> state <sizeof state_t> out <sizeof out_t>
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include PROBE_HEADER

#define PROBE_CAT_(a, b) a##b
#define PROBE_CAT(a, b) PROBE_CAT_(a, b)
#define PROBE_STATE_T PROBE_CAT(PROBE_NAME, _state_t)
#define PROBE_OUT_T PROBE_CAT(PROBE_NAME, _out_t)
#define PROBE_REAL_T PROBE_CAT(PROBE_NAME, _real_t)
#define PROBE_INIT PROBE_CAT(PROBE_NAME, _init)
#define PROBE_STEP PROBE_CAT(PROBE_NAME, _step)

#define PROBE_PAINT_WORDS (2048U)          /* 8 KiB painted below the caller */
#define PROBE_PATTERN (0xA5C3F00DUL)
#define PROBE_SAMPLES (240U)

static PROBE_STATE_T probe_state;
static PROBE_OUT_T probe_out;

static uint32_t probe_depth(void) __attribute__((noinline));

/* Paint, run the sweep, scan. Returns the deepest stack use of _step() in bytes
 * below this function's stack pointer. */
static uint32_t probe_depth(void)
{
    uintptr_t sp;
    volatile uint32_t *bottom;
    uint32_t i;
    uint32_t used = 0U;
    const PROBE_REAL_T scale = (PROBE_REAL_T)PROBE_SCALE;

    __asm__ volatile ("mov %0, sp" : "=r"(sp));
    bottom = (volatile uint32_t *)(sp - (4U * PROBE_PAINT_WORDS));
    for (i = 0U; i < PROBE_PAINT_WORDS; i++) {
        bottom[i] = PROBE_PATTERN;
    }

    PROBE_INIT(&probe_state);
    for (i = 0U; i < PROBE_SAMPLES; i++) {
        /* references and measurements from -scale to 2 scale: tracking, saturation at
         * both limits, supervisor switches */
#ifdef PROBE_NY
        /* a MIMO controller (issue 19): every output swept, each with its own phase */
        PROBE_REAL_T y_ref[PROBE_NY];
        PROBE_REAL_T y_meas[PROBE_NY];
        uint32_t j;
        for (j = 0U; j < (uint32_t)PROBE_NY; j++) {
            y_ref[j] = (scale * (PROBE_REAL_T)(int32_t)(((i + 13U * j) / 40U) % 4U)) / (PROBE_REAL_T)2;
            y_meas[j] = (scale * (PROBE_REAL_T)((int32_t)((i + 3U * j) % 7U) - 2)) / (PROBE_REAL_T)3;
        }
        PROBE_STEP(&probe_state, y_meas, y_ref, &probe_out);
#else
        const PROBE_REAL_T y_ref = (scale * (PROBE_REAL_T)(int32_t)((i / 40U) % 4U)) / (PROBE_REAL_T)2;
        const PROBE_REAL_T y_meas = (scale * (PROBE_REAL_T)((int32_t)(i % 7U) - 2)) / (PROBE_REAL_T)3;
        PROBE_STEP(&probe_state, y_meas, y_ref, &probe_out);
#endif
    }
    {
        /* the non-finite input path */
        volatile PROBE_REAL_T zero = (PROBE_REAL_T)0;
#ifdef PROBE_NY
        PROBE_REAL_T y_bad[PROBE_NY];
        PROBE_REAL_T y_one[PROBE_NY];
        uint32_t j;
        for (j = 0U; j < (uint32_t)PROBE_NY; j++) {
            y_bad[j] = zero / zero;
            y_one[j] = (PROBE_REAL_T)1;
        }
        PROBE_STEP(&probe_state, y_bad, y_one, &probe_out);
#else
        PROBE_STEP(&probe_state, zero / zero, (PROBE_REAL_T)1, &probe_out);
#endif
    }

    for (i = 0U; i < PROBE_PAINT_WORDS; i++) {
        if (bottom[i] != PROBE_PATTERN) {
            used = 4U * (PROBE_PAINT_WORDS - i);
            break;
        }
    }
    return used;
}

int main(void)
{
    const uint32_t used = probe_depth();

    (void)printf("# stack %lu state %lu out %lu\n", (unsigned long)used,
                 (unsigned long)sizeof(PROBE_STATE_T), (unsigned long)sizeof(PROBE_OUT_T));
    /* a depth equal to the painted area means the paint was too shallow */
    return (used == 0U || used >= 4U * PROBE_PAINT_WORDS) ? 2 : 0;
}
