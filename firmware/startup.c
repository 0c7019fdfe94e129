/*
 * startup.c - bare-metal start-up code for the Cortex-M4F PIL harness.
 *
 * Target: QEMU "mps2-an386" machine (Cortex-M4 with FPv4-SP FPU),
 *         newlib + librdimon (ARM semihosting), linked with
 *         --specs=rdimon.specs -nostartfiles and firmware/link.ld.
 *
 * Contents:
 *   - the exception vector table (section ".isr_vector", placed at address 0
 *     by link.ld, which is where VTOR points after reset);
 *   - Reset_Handler: enables the FPU, copies .data, zeroes .bss, opens the
 *     semihosting stdio handles, runs static constructors, calls main() and
 *     passes its return value to exit();
 *   - HardFault_Handler: reports the fault registers and the faulting PC on
 *     the semihosting console and terminates QEMU with exit status 97, so a
 *     crashed program never hangs the test run;
 *   - Default_Handler: any other (unexpected) exception or interrupt
 *     terminates QEMU with exit status 98;
 *   - _sbrk: a bounded allocator over the fixed ".libc_pool" region of
 *     link.ld; the harness uses no dynamic memory, but newlib's stdio and
 *     its floating-point printf need a few small internal buffers;
 *   - empty _init/_fini (required by newlib's __libc_init_array when
 *     linking with -nostartfiles).
 *
 * Exit status convention (as seen by the host through QEMU):
 *     0          main() returned 0 / exit(0)
 *     n          exit(n), passed through SYS_EXIT_EXTENDED by librdimon
 *     97         HardFault (including escalated MemManage/BusFault/UsageFault,
 *                __builtin_trap(), undefined instructions, integer division
 *                by zero, bad memory accesses)
 *     98         unexpected exception or interrupt (Default_Handler)
 *
 * MISRA C:2012 notes (advisory "MISRA-minded" style, not a compliance claim):
 *   - fixed-width integer types, explicit casts, braces on every body, no
 *     recursion, no dynamic memory in this file, single point of exit;
 *   - documented deviations:
 *       Dir 4.3 / Rule 1.2  inline assembly and GCC attributes are needed
 *                           for the semihosting trap, the fault-handler
 *                           entry and section placement; they are confined
 *                           to this file;
 *       Rule 11.4 / 11.6    integer <-> pointer conversions for the
 *                           memory-mapped System Control Block registers and
 *                           the linker-defined symbols;
 *       Rule 21.2           _init, _fini, _sbrk and the linker symbols use
 *                           reserved identifiers because newlib/the linker
 *                           script require these exact names;
 *       Rule 8.4            the handlers have external linkage without a
 *                           header because only the vector table uses them.
 */

#include <errno.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>

/* ------------------------------------------------------------------------ */
/* Symbols provided by link.ld                                              */
/* ------------------------------------------------------------------------ */

/* Declared as arrays so that only their addresses are ever used. */
extern uint32_t __stack_top[];        /* initial main stack pointer        */
extern uint32_t __data_load_start[];  /* .data image in flash (LMA)        */
extern uint32_t __data_start[];       /* .data in RAM (VMA), word aligned  */
extern uint32_t __data_end[];
extern uint32_t __bss_start[];        /* .bss in RAM, word aligned         */
extern uint32_t __bss_end[];
extern uint8_t __libc_pool_start[];   /* newlib-internal allocation pool   */
extern uint8_t __libc_pool_end[];
extern uint8_t __ram_start[];         /* whole RAM region                  */
extern uint8_t __ram_end[];

/* ------------------------------------------------------------------------ */
/* External functions                                                       */
/* ------------------------------------------------------------------------ */

extern int main(void);
extern void initialise_monitor_handles(void);  /* librdimon: opens stdio  */
extern void __libc_init_array(void);           /* newlib: constructors    */

/* ------------------------------------------------------------------------ */
/* Prototypes of the functions defined here                                 */
/* ------------------------------------------------------------------------ */

void Reset_Handler(void) __attribute__((noreturn));
void HardFault_Handler(void) __attribute__((naked, noreturn));
void Default_Handler(void) __attribute__((noreturn));
void pil_hardfault_report(const uint32_t *frame, uint32_t exc_return)
    __attribute__((noreturn, used));
void _init(void);
void _fini(void);
void *_sbrk(ptrdiff_t increment);

/* ------------------------------------------------------------------------ */
/* Constants                                                                */
/* ------------------------------------------------------------------------ */

/* System Control Block registers (ARMv7-M ARM, section B3.2). */
#define SCB_CCR_ADDR    (0xE000ED14UL)   /* Configuration and Control     */
#define SCB_CFSR_ADDR   (0xE000ED28UL)   /* Configurable Fault Status     */
#define SCB_HFSR_ADDR   (0xE000ED2CUL)   /* HardFault Status              */
#define SCB_MMFAR_ADDR  (0xE000ED34UL)   /* MemManage Fault Address       */
#define SCB_BFAR_ADDR   (0xE000ED38UL)   /* BusFault Address              */
#define SCB_CPACR_ADDR  (0xE000ED88UL)   /* Coprocessor Access Control    */

#define REG32(addr)     (*(volatile uint32_t *)(addr))

#define CPACR_CP10_CP11_FULL  (0x00F00000UL)  /* CP10+CP11 full access    */
#define CCR_DIV_0_TRP         (0x00000010UL)  /* trap integer div by zero */

/* ARM semihosting (Arm "Semihosting for AArch32 and AArch64", v2.0). */
#define SH_SYS_WRITE0          (0x04UL)
#define SH_SYS_EXIT            (0x18UL)
#define SH_SYS_EXIT_EXTENDED   (0x20UL)
#define SH_ADP_APPLICATION_EXIT   (0x20026UL)
#define SH_ADP_RUNTIME_ERROR      (0x20023UL)

#define PIL_EXIT_HARDFAULT     (97UL)
#define PIL_EXIT_UNEXPECTED    (98UL)

/* Number of external interrupt lines given a vector (mps2-an386 uses 32). */
#define PIL_NUM_IRQ            (32U)

/* ------------------------------------------------------------------------ */
/* Semihosting primitives (usable from any context, no libc involved)       */
/* ------------------------------------------------------------------------ */

/**
 * Issue a semihosting request (BKPT 0xAB, Thumb).
 * @param op   semihosting operation number (r0)
 * @param arg  operation argument or parameter block address (r1)
 * @return     the value returned by the host in r0
 */
static uint32_t sh_call(uint32_t op, uint32_t arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register uint32_t r1 __asm__("r1") = arg;

    __asm__ volatile ("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

/**
 * Write a NUL-terminated string to the semihosting console (QEMU stdout).
 * @param text string to write
 */
static void sh_write0(const char *text)
{
    (void)sh_call(SH_SYS_WRITE0, (uint32_t)(uintptr_t)text);
}

/**
 * Terminate the simulation with the given exit status, without running any
 * libc code (atexit handlers, stdio flush), so it is safe inside a fault
 * handler even when the C library state is corrupted.
 * @param status exit status reported to the host (QEMU's own exit status)
 */
static void sh_exit(uint32_t status) __attribute__((noreturn));
static void sh_exit(uint32_t status)
{
    static uint32_t block[2];

    block[0] = SH_ADP_APPLICATION_EXIT;
    block[1] = status;
    (void)sh_call(SH_SYS_EXIT_EXTENDED, (uint32_t)(uintptr_t)&block[0]);

    /* Only reached if the host lacks SYS_EXIT_EXTENDED: a run-time-error
     * SYS_EXIT still makes QEMU exit with a non-zero status (1). */
    (void)sh_call(SH_SYS_EXIT, SH_ADP_RUNTIME_ERROR);

    for (;;)
    {
        /* Not reached under QEMU. */
    }
}

/**
 * Format a 32-bit value as "0x" followed by 8 hexadecimal digits.
 * @param value value to format
 * @param out   buffer of at least 11 characters (receives a NUL terminator)
 */
static void format_hex32(uint32_t value, char out[11])
{
    static const char digits[16] = {
        '0', '1', '2', '3', '4', '5', '6', '7',
        '8', '9', 'a', 'b', 'c', 'd', 'e', 'f'
    };
    uint32_t i;

    out[0] = '0';
    out[1] = 'x';
    for (i = 0U; i < 8U; i++)
    {
        const uint32_t shift = 28U - (4U * i);
        out[2U + i] = digits[(value >> shift) & 0xFU];
    }
    out[10] = '\0';
}

/**
 * Write "<label><value as hex>" to the semihosting console.
 */
static void report_reg(const char *label, uint32_t value)
{
    char hex[11];

    format_hex32(value, hex);
    sh_write0(label);
    sh_write0(hex);
}

/* ------------------------------------------------------------------------ */
/* Exception handlers                                                       */
/* ------------------------------------------------------------------------ */

/**
 * Reset entry point: prepares the C run-time environment and runs main().
 */
void Reset_Handler(void)
{
    const uint32_t data_words =
        (uint32_t)(((uintptr_t)__data_end - (uintptr_t)__data_start) / 4U);
    const uint32_t bss_words =
        (uint32_t)(((uintptr_t)__bss_end - (uintptr_t)__bss_start) / 4U);
    uint32_t i;

    /* 1. Enable the FPU (CP10/CP11) before any floating-point instruction
     *    can execute; the barriers make the change effective at once. */
    REG32(SCB_CPACR_ADDR) |= CPACR_CP10_CP11_FULL;
    __asm__ volatile ("dsb\n\tisb" : : : "memory");

    /* 2. Trap integer division by zero (UsageFault -> HardFault) instead of
     *    silently returning 0, so such a bug ends the run with status 97. */
    REG32(SCB_CCR_ADDR) |= CCR_DIV_0_TRP;

    /* 3. Copy initialised data from flash to RAM. */
    for (i = 0U; i < data_words; i++)
    {
        __data_start[i] = __data_load_start[i];
    }

    /* 4. Zero-initialise .bss. */
    for (i = 0U; i < bss_words; i++)
    {
        __bss_start[i] = 0U;
    }

    /* 5. Open the semihosting stdin/stdout/stderr handles used by newlib. */
    initialise_monitor_handles();

    /* 6. Run static constructors (.preinit_array, _init, .init_array). */
    __libc_init_array();

    /* 7. Run the application; its return value becomes the exit status. */
    exit(main());
}

/**
 * HardFault entry: selects the stack that holds the exception frame (MSP or
 * PSP, from bit 2 of EXC_RETURN in LR) and tail-calls the C reporter.
 * Naked, so it must contain only basic assembly.
 */
void HardFault_Handler(void)
{
    __asm__ volatile (
        "tst   lr, #4                 \n\t"
        "ite   eq                     \n\t"
        "mrseq r0, msp                \n\t"
        "mrsne r0, psp                \n\t"
        "mov   r1, lr                 \n\t"
        "b     pil_hardfault_report   \n\t"
    );
}

/**
 * Report a HardFault on the semihosting console and stop QEMU with status 97.
 * @param frame       the stacked exception frame (r0-r3, r12, lr, pc, xpsr)
 * @param exc_return  the EXC_RETURN value found in LR on exception entry
 */
void pil_hardfault_report(const uint32_t *frame, uint32_t exc_return)
{
    const uint32_t cfsr = REG32(SCB_CFSR_ADDR);
    const uint32_t hfsr = REG32(SCB_HFSR_ADDR);
    const uint32_t mmfar = REG32(SCB_MMFAR_ADDR);
    const uint32_t bfar = REG32(SCB_BFAR_ADDR);

    sh_write0("\n# PIL HARDFAULT");
    report_reg(" CFSR=", cfsr);
    report_reg(" HFSR=", hfsr);
    report_reg(" MMFAR=", mmfar);
    report_reg(" BFAR=", bfar);
    report_reg(" EXC_RETURN=", exc_return);
    /* The frame pointer is only trusted if it lies in RAM (a stack overflow
     * may have left it outside); the stacked PC and LR are entries 6 and 5. */
    if (((uintptr_t)frame >= (uintptr_t)__ram_start) &&
        ((uintptr_t)frame <= ((uintptr_t)__ram_end - 32U)))
    {
        report_reg(" PC=", frame[6]);
        report_reg(" LR=", frame[5]);
    }
    sh_write0("\n");
    sh_exit(PIL_EXIT_HARDFAULT);
}

/**
 * Handler for every exception or interrupt the harness does not expect.
 */
void Default_Handler(void)
{
    sh_write0("\n# PIL UNEXPECTED EXCEPTION\n");
    sh_exit(PIL_EXIT_UNEXPECTED);
}

/* ------------------------------------------------------------------------ */
/* Vector table                                                             */
/* ------------------------------------------------------------------------ */

typedef void (*vector_handler_t)(void);

/* Entry 0 is the initial stack pointer (a data address), the others are
 * handler addresses; the union avoids object <-> function pointer casts. */
typedef union
{
    const uint32_t *stack_top;
    vector_handler_t handler;
    uint32_t reserved;
} vector_entry_t;

#define VEC_HANDLER(fn)   { .handler = (fn) }
#define VEC_RESERVED      { .reserved = 0UL }

__attribute__((section(".isr_vector"), used))
const vector_entry_t g_pil_vector_table[16U + PIL_NUM_IRQ] = {
    { .stack_top = __stack_top },        /*  0 initial MSP               */
    VEC_HANDLER(Reset_Handler),          /*  1 Reset                     */
    VEC_HANDLER(Default_Handler),        /*  2 NMI                       */
    VEC_HANDLER(HardFault_Handler),      /*  3 HardFault                 */
    VEC_HANDLER(Default_Handler),        /*  4 MemManage (escalates if
                                                disabled, the default)   */
    VEC_HANDLER(Default_Handler),        /*  5 BusFault                  */
    VEC_HANDLER(Default_Handler),        /*  6 UsageFault                */
    VEC_RESERVED,                        /*  7                           */
    VEC_RESERVED,                        /*  8                           */
    VEC_RESERVED,                        /*  9                           */
    VEC_RESERVED,                        /* 10                           */
    VEC_HANDLER(Default_Handler),        /* 11 SVCall                    */
    VEC_HANDLER(Default_Handler),        /* 12 DebugMonitor              */
    VEC_RESERVED,                        /* 13                           */
    VEC_HANDLER(Default_Handler),        /* 14 PendSV                    */
    VEC_HANDLER(Default_Handler),        /* 15 SysTick                   */
    /* 16.. external interrupts: none is enabled by the harness. */
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler),
    VEC_HANDLER(Default_Handler), VEC_HANDLER(Default_Handler)
};

/* ------------------------------------------------------------------------ */
/* C library support                                                        */
/* ------------------------------------------------------------------------ */

/**
 * Bounded replacement for librdimon's (weak) _sbrk: hands out memory from
 * the fixed .libc_pool region only, never growing towards the stack.
 * @param increment number of bytes requested (may be 0)
 * @return previous break, or (void *)-1 when the pool is exhausted
 */
void *_sbrk(ptrdiff_t increment)
{
    static uintptr_t brk = 0U;
    const uintptr_t pool_start = (uintptr_t)__libc_pool_start;
    const uintptr_t pool_end = (uintptr_t)__libc_pool_end;
    void *result = (void *)-1;

    if (brk == 0U)
    {
        brk = pool_start;
    }

    if (increment >= 0)
    {
        if ((uintptr_t)increment <= (pool_end - brk))
        {
            result = (void *)brk;
            brk += (uintptr_t)increment;
        }
    }
    else
    {
        /* newlib may hand memory back with a negative increment. */
        const uintptr_t decrement = (uintptr_t)(-increment);
        if (decrement <= (brk - pool_start))
        {
            result = (void *)brk;
            brk -= decrement;
        }
    }

    if (result == (void *)-1)
    {
        errno = ENOMEM;
    }

    return result;
}

/** Empty: no .init section code is used (crti/crtn are not linked). */
void _init(void)
{
}

/** Empty: no .fini section code is used (crti/crtn are not linked). */
void _fini(void)
{
}
