/*
 * link.ld - linker script for the Cortex-M4F PIL harness on QEMU mps2-an386.
 *
 * QEMU mps2-an386 memory used here (hw/arm/mps2.c):
 *   0x00000000 .. 0x003FFFFF  ZBT SSRAM1, 4 MiB   -> "FLASH" (code, const
 *                             tables, .data load image; QEMU loads the ELF
 *                             here and fetches the vector table from 0)
 *   0x20000000 .. 0x203FFFFF  ZBT SSRAM2/3, 4 MiB -> "RAM"
 *
 * RAM layout (low to high):
 *   .stack      16 KiB main stack, at the very bottom of RAM.  Below RAM,
 *               QEMU maps a "reserved" region where writes are silently
 *               ignored, so startup.c programs an MPU no-access region over
 *               0x10000000..0x1FFFFFFF: a stack overflow then faults at once
 *               (HardFault, exit status 97) instead of corrupting anything
 *   .data       initialised variables (copied from flash by Reset_Handler)
 *   .bss        zero-initialised variables (cleared by Reset_Handler)
 *   .fault_stack 1 KiB stack the HardFault handler switches to, so faults
 *               are reported even when the main stack is exhausted
 *   .libc_pool  fixed 64 KiB pool used only by newlib internals (stdio
 *               buffers, printf's floating-point conversion) through the
 *               bounded _sbrk in startup.c; the application itself has no
 *               heap and must not use malloc.
 *
 * Symbols exported to startup.c: __stack_top, __stack_bottom,
 * __data_load_start, __data_start, __data_end, __bss_start, __bss_end,
 * __fault_stack_top, __libc_pool_start, __libc_pool_end, __ram_start,
 * __ram_end (and `end`, referenced by librdimon).
 */

ENTRY(Reset_Handler)

MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

__stack_size       = 16K;
__fault_stack_size = 1K;
__libc_pool_size   = 64K;

__ram_start = ORIGIN(RAM);
__ram_end   = ORIGIN(RAM) + LENGTH(RAM);

SECTIONS
{
    /* Vector table first: VTOR resets to 0. */
    .isr_vector ORIGIN(FLASH) :
    {
        KEEP(*(.isr_vector))
    } > FLASH

    .text :
    {
        . = ALIGN(4);
        *(.text .text.* .gnu.linkonce.t.*)
        *(.glue_7) *(.glue_7t) *(.vfp11_veneer) *(.v4_bx)
        KEEP(*(.init))
        KEEP(*(.fini))
        . = ALIGN(4);
    } > FLASH

    /* Constant data, including the (possibly large) generated tables. */
    .rodata :
    {
        . = ALIGN(8);
        *(.rodata .rodata.* .gnu.linkonce.r.*)
        . = ALIGN(4);
    } > FLASH

    /* Unwind tables pulled in by libgcc/libm objects. */
    .ARM.extab :
    {
        *(.ARM.extab* .gnu.linkonce.armextab.*)
    } > FLASH

    .ARM.exidx :
    {
        __exidx_start = .;
        *(.ARM.exidx* .gnu.linkonce.armexidx.*)
        __exidx_end = .;
    } > FLASH

    /* Constructor/destructor tables walked by newlib's __libc_init_array. */
    .preinit_array :
    {
        . = ALIGN(4);
        PROVIDE_HIDDEN(__preinit_array_start = .);
        KEEP(*(.preinit_array*))
        PROVIDE_HIDDEN(__preinit_array_end = .);
    } > FLASH

    .init_array :
    {
        . = ALIGN(4);
        PROVIDE_HIDDEN(__init_array_start = .);
        KEEP(*(SORT(.init_array.*)))
        KEEP(*(.init_array*))
        PROVIDE_HIDDEN(__init_array_end = .);
    } > FLASH

    .fini_array :
    {
        . = ALIGN(4);
        PROVIDE_HIDDEN(__fini_array_start = .);
        KEEP(*(SORT(.fini_array.*)))
        KEEP(*(.fini_array*))
        PROVIDE_HIDDEN(__fini_array_end = .);
        . = ALIGN(8);
    } > FLASH

    /* Main stack at the bottom of RAM (full-descending, 8-byte aligned). */
    .stack (NOLOAD) : ALIGN(8)
    {
        __stack_bottom = .;
        . = . + __stack_size;
        . = ALIGN(8);
        __stack_top = .;
    } > RAM

    .data : ALIGN(8)
    {
        __data_start = .;
        *(.data .data.* .gnu.linkonce.d.*)
        . = ALIGN(4);
        __data_end = .;
    } > RAM AT > FLASH

    __data_load_start = LOADADDR(.data);

    .bss (NOLOAD) : ALIGN(4)
    {
        __bss_start = .;
        *(.bss .bss.* .gnu.linkonce.b.*)
        *(COMMON)
        . = ALIGN(4);
        __bss_end = .;
    } > RAM

    .fault_stack (NOLOAD) : ALIGN(8)
    {
        . = . + __fault_stack_size;
        . = ALIGN(8);
        __fault_stack_top = .;
    } > RAM

    .libc_pool (NOLOAD) : ALIGN(8)
    {
        __libc_pool_start = .;
        PROVIDE(end = .);
        PROVIDE(__end__ = .);
        . = . + __libc_pool_size;
        __libc_pool_end = .;
    } > RAM

}

ASSERT(g_pil_vector_table == ORIGIN(FLASH), "vector table must be at address 0")
ASSERT(__stack_bottom == ORIGIN(RAM), "stack must start at the bottom of RAM (MPU guard below it)")
ASSERT((__stack_top - __stack_bottom) >= 16K, "stack smaller than 16 KiB")
ASSERT((__data_start % 4) == 0 && (__data_end % 4) == 0, ".data not word aligned")
ASSERT((__bss_start % 4) == 0 && (__bss_end % 4) == 0, ".bss not word aligned")
