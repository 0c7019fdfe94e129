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
 *   - Reset_Handler: enables the FPU, arms the stack-overflow guard (MPU),
 *     traps integer division by zero, copies .data, zeroes .bss, opens the
 *     semihosting stdio handles, runs static constructors, calls main() and
 *     passes its return value to exit();
 *   - HardFault_Handler: switches to a dedicated fault stack, reports the
 *     fault registers and the faulting PC on QEMU's stdout (one line
 *     starting with "# PIL HARDFAULT", written with semihosting calls only,
 *     no libc) and terminates QEMU
 *     with exit status 97, so a crashed program never hangs the test run;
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
 *                by zero, bad memory accesses, main stack overflow)
 *     98         unexpected exception or interrupt (Default_Handler)
 *     1          abort() (librdimon reports a run-time error)
 *   Note: exit statuses are taken modulo 256 by the host (exit(256) -> 0).
 *   If even the fault handler faults, QEMU itself aborts ("Lockup") with a
 *   non-zero status (SIGABRT, 134 from a shell).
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
 *       Rule 8.11           the linker-defined symbols are declared as
 *                           arrays of unknown size (only their addresses
 *                           exist);
 *       Rule 19.2           the vector table entry is a union, so that the
 *                           initial stack pointer (a data address) and the
 *                           handler addresses share one array without
 *                           object/function pointer casts;
 *       Rule 21.8           Reset_Handler passes main()'s result to exit(),
 *                           which is how the status reaches the host.
 * Checked with: cppcheck --addon=misra --std=c99 (remaining findings are the
 * deviations above).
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
extern uint32_t __fault_stack_top[];  /* stack used by HardFault_Handler   */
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
#define MPU_CTRL_ADDR   (0xE000ED94UL)   /* MPU Control                   */
#define MPU_RBAR_ADDR   (0xE000ED9CUL)   /* MPU Region Base Address       */
#define MPU_RASR_ADDR   (0xE000EDA0UL)   /* MPU Region Attribute and Size */

#define REG32(addr)     (*(volatile uint32_t *)(addr))

#define CPACR_CP10_CP11_FULL  (0x00F00000UL)  /* CP10+CP11 full access    */
#define CCR_DIV_0_TRP         (0x00000010UL)  /* trap integer div by zero */

/* Stack guard: MPU region 0 = 0x10000000..0x1FFFFFFF (256 MiB, directly
 * below RAM and hence below the stack), no access, execute never. */
#define MPU_GUARD_BASE        (0x10000000UL)
#define MPU_RBAR_VALID        (0x00000010UL)
#define MPU_GUARD_REGION      (0x00000000UL)
#define MPU_RASR_XN           (0x10000000UL)  /* AP = 000: no access      */
#define MPU_RASR_SIZE_256M    (27UL << 1)     /* size = 2^(27+1) bytes    */
#define MPU_RASR_ENABLE       (0x00000001UL)
#define MPU_CTRL_ENABLE       (0x00000001UL)
#define MPU_CTRL_PRIVDEFENA   (0x00000004UL)  /* default map elsewhere    */

/* ARM semihosting (Arm "Semihosting for AArch32 and AArch64", v2.0). */
#define SH_SYS_OPEN            (0x01UL)
#define SH_SYS_WRITE0          (0x04UL)
#define SH_SYS_WRITE           (0x05UL)
#define SH_SYS_EXIT            (0x18UL)
#define SH_SYS_EXIT_EXTENDED   (0x20UL)
#define SH_ADP_APPLICATION_EXIT   (0x20026UL)
#define SH_ADP_RUNTIME_ERROR      (0x20023UL)
#define SH_OPEN_MODE_W            (4UL)           /* fopen "w"            */
#define SH_INVALID_HANDLE         (0xFFFFFFFFU)   /* SYS_OPEN failure (-1)*/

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
 * Write a NUL-terminated string to QEMU's stdout, on a semihosting handle of
 * its own (":tt" opened for writing), so fault reports appear in the same
 * stream as the program's printf output.  Falls back to SYS_WRITE0 (QEMU's
 * semihosting console, i.e. its stderr) if the open fails.
 * @param text string to write
 */
static void sh_print(const char *text)
{
    static uint32_t handle = SH_INVALID_HANDLE;
    static const char tt_name[] = ":tt";
    uint32_t block[3];
    uint32_t len = 0U;

    while (text[len] != '\0')
    {
        len++;
    }

    if (handle == SH_INVALID_HANDLE)
    {
        block[0] = (uint32_t)(uintptr_t)&tt_name[0];
        block[1] = SH_OPEN_MODE_W;
        block[2] = (uint32_t)(sizeof(tt_name) - 1U);
        handle = sh_call(SH_SYS_OPEN, (uint32_t)(uintptr_t)&block[0]);
    }

    if (handle != SH_INVALID_HANDLE)
    {
        block[0] = handle;
        block[1] = (uint32_t)(uintptr_t)text;
        block[2] = len;
        (void)sh_call(SH_SYS_WRITE, (uint32_t)(uintptr_t)&block[0]);
    }
    else
    {
        (void)sh_call(SH_SYS_WRITE0, (uint32_t)(uintptr_t)text);
    }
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
 * Write "<label><value as hex>" to QEMU's stdout (see sh_print).
 * @param label text printed before the value
 * @param value value printed as 0x%08x
 */
static void report_reg(const char *label, uint32_t value)
{
    char hex[11];

    format_hex32(value, hex);
    sh_print(label);
    sh_print(hex);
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

    /* 2. Stack-overflow guard.  The main stack sits at the bottom of RAM
     *    (link.ld) and QEMU silently ignores writes just below RAM, so make
     *    that area no-access: the first push past the stack bottom faults.
     *    All other addresses keep the default memory map (PRIVDEFENA). */
    REG32(MPU_RBAR_ADDR) = MPU_GUARD_BASE | MPU_RBAR_VALID | MPU_GUARD_REGION;
    REG32(MPU_RASR_ADDR) = MPU_RASR_XN | MPU_RASR_SIZE_256M | MPU_RASR_ENABLE;
    REG32(MPU_CTRL_ADDR) = MPU_CTRL_PRIVDEFENA | MPU_CTRL_ENABLE;
    __asm__ volatile ("dsb\n\tisb" : : : "memory");

    /* 3. Trap integer division by zero (UsageFault -> HardFault) instead of
     *    silently returning 0, so such a bug ends the run with status 97. */
    REG32(SCB_CCR_ADDR) |= CCR_DIV_0_TRP;

    /* 4. Copy initialised data from flash to RAM. */
    for (i = 0U; i < data_words; i++)
    {
        __data_start[i] = __data_load_start[i];
    }

    /* 5. Zero-initialise .bss. */
    for (i = 0U; i < bss_words; i++)
    {
        __bss_start[i] = 0U;
    }

    /* 6. Open the semihosting stdin/stdout/stderr handles used by newlib. */
    initialise_monitor_handles();

    /* 7. Run static constructors (.preinit_array, _init, .init_array). */
    __libc_init_array();

    /* 8. Run the application; its return value becomes the exit status. */
    exit(main());
}

/**
 * HardFault entry: selects the stack that holds the exception frame (MSP or
 * PSP, from bit 2 of EXC_RETURN in LR), then moves MSP to the dedicated
 * fault stack (the main stack may be exhausted; the handler never returns)
 * and tail-calls the C reporter.  Naked, so it contains only assembly and
 * touches no stack before the switch.
 */
void HardFault_Handler(void)
{
    __asm__ volatile (
        "tst   lr, #4                  \n\t"
        "ite   eq                      \n\t"
        "mrseq r0, msp                 \n\t"
        "mrsne r0, psp                 \n\t"
        "mov   r1, lr                  \n\t"
        "ldr   r2, =__fault_stack_top  \n\t"
        "msr   msp, r2                 \n\t"
        "isb                           \n\t"
        "b     pil_hardfault_report    \n\t"
        ".ltorg                        \n\t"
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

    sh_print("\n# PIL HARDFAULT");
    report_reg(" CFSR=", cfsr);
    report_reg(" HFSR=", hfsr);
    report_reg(" MMFAR=", mmfar);
    report_reg(" BFAR=", bfar);
    report_reg(" EXC_RETURN=", exc_return);
    /* The frame pointer is only trusted if it lies in RAM (after a stack
     * overflow it points into the guard region, whose reads would fault
     * again); the stacked PC and LR are entries 6 and 5. */
    if (((uintptr_t)frame >= (uintptr_t)__ram_start) &&
        ((uintptr_t)frame <= ((uintptr_t)__ram_end - 32U)))
    {
        report_reg(" PC=", frame[6]);
        report_reg(" LR=", frame[5]);
    }
    sh_print("\n");
    sh_exit(PIL_EXIT_HARDFAULT);
}

/**
 * Handler for every exception or interrupt the harness does not expect.
 */
void Default_Handler(void)
{
    uint32_t ipsr;

    /* IPSR holds the active exception number (2 = NMI, 16 + n = IRQ n). */
    __asm__ volatile ("mrs %0, ipsr" : "=r"(ipsr));
    sh_print("\n# PIL UNEXPECTED EXCEPTION");
    report_reg(" IPSR=", ipsr);
    sh_print("\n");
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

/* Referenced by name from link.ld only (an ASSERT checks it is at 0). */
extern const vector_entry_t g_pil_vector_table[16U + PIL_NUM_IRQ];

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
