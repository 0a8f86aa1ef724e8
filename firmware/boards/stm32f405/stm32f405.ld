/* Linker script for the STM32F405RG (RM0090 2.3 memory map, 3.3 flash sectors): 1 MiB flash,
 * 128 KiB SRAM (.data, .bss, the 8 KiB stack at its top) + 64 KiB CCM (declared, unused: QEMU 7.2's
 * netduinoplus2 maps no CCM, and the same image must boot there). Sector 0 holds the vectors, the image header
 * and the start-up code; sectors 1-2 are the storage pair (never in the image: left blank, 0xFF in
 * the .bin); the rest of the code starts at sector 3. */
ENTRY(Reset_Handler)

MEMORY
{
    FLASH0  (rx)  : ORIGIN = 0x08000000, LENGTH = 16K
    STORAGE (r)   : ORIGIN = 0x08004000, LENGTH = 32K
    FLASH   (rx)  : ORIGIN = 0x0800C000, LENGTH = 1024K - 48K
    RAM     (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
    CCM     (rw)  : ORIGIN = 0x10000000, LENGTH = 64K
}

_stack_size = 8K;
_estack = ORIGIN(RAM) + LENGTH(RAM);

SECTIONS
{
    .isr_vector ORIGIN(FLASH0) :
    {
        KEEP(*(.isr_vector))
        . = 0x200;                       /* BOARD_IMAGE_HEADER_OFFSET */
        KEEP(*(.image_header))
        *startup.o(.text .text.*)
        . = ALIGN(4);
    } > FLASH0

    .text :
    {
        *(.text .text.*)
        *(.rodata .rodata.*)
        KEEP(*(.init)) KEEP(*(.fini))
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

    .init_array : { KEEP(*(SORT(.init_array.*))) KEEP(*(.init_array)) } > FLASH
    .fini_array : { KEEP(*(SORT(.fini_array.*))) KEEP(*(.fini_array)) } > FLASH

    _sidata = LOADADDR(.data);
    .data : ALIGN(4)
    {
        _sdata = .;
        *(.data .data.*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > FLASH

    .bss (NOLOAD) : ALIGN(4)
    {
        _sbss = .;
        *(.bss .bss.*) *(COMMON)
        . = ALIGN(4);
        _ebss = .;
    } > RAM

    /* the stack: the top _stack_size bytes of SRAM, growing down from _estack */
    ASSERT(_ebss + _stack_size <= _estack, "static RAM leaves no room for the stack")

    _image_end = LOADADDR(.data) + SIZEOF(.data);

    /DISCARD/ : { *(.ARM.attributes.discard) }
}
