/* Linker script for QEMU mps2-an386 (Cortex-M4F).
 * QEMU hw/arm/mps2.c (AN385/AN386): ZBT SSRAM1 4 MiB at 0x00000000 (code,
 * vector table at 0), ZBT SSRAM2&3 4 MiB at 0x20000000 (data), PSRAM 16 MiB
 * at 0x21000000 (unused here).  All of it is plain RAM in QEMU.
 * Override sizes with -Wl,--defsym=__stack_size=... */
ENTRY(Reset_Handler)

MEMORY
{
  CODE (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

PROVIDE(__stack_size = 0x10000);   /* 64 KiB, painted at reset */

SECTIONS
{
  .text :
  {
    KEEP(*(.isr_vector))
    *(.text .text.*)
    *(.rodata .rodata.*)
    KEEP(*(.init)) KEEP(*(.fini))
    . = ALIGN(4);
    PROVIDE_HIDDEN(__preinit_array_start = .); KEEP(*(.preinit_array)) PROVIDE_HIDDEN(__preinit_array_end = .);
    PROVIDE_HIDDEN(__init_array_start = .);    KEEP(*(SORT(.init_array.*))) KEEP(*(.init_array)) PROVIDE_HIDDEN(__init_array_end = .);
    PROVIDE_HIDDEN(__fini_array_start = .);    KEEP(*(SORT(.fini_array.*))) KEEP(*(.fini_array)) PROVIDE_HIDDEN(__fini_array_end = .);
    . = ALIGN(4);
  } > CODE

  .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > CODE
  .ARM.exidx : { __exidx_start = .; *(.ARM.exidx* .gnu.linkonce.armexidx.*) __exidx_end = .; } > CODE

  _sidata = LOADADDR(.data);
  .data : ALIGN(4)
  {
    _sdata = .;
    *(.data .data.*)
    . = ALIGN(4);
    _edata = .;
  } > RAM AT > CODE

  .bss (NOLOAD) : ALIGN(4)
  {
    _sbss = .;
    *(.bss .bss.*) *(COMMON)
    . = ALIGN(8);
    _ebss = .;
  } > RAM

  /* heap: from end of .bss up to the bottom of the stack */
  end = _ebss; PROVIDE(__end__ = _ebss);
  _estack = ORIGIN(RAM) + LENGTH(RAM);
  _sstack = _estack - __stack_size;
  __heap_limit = _sstack;
  ASSERT(_ebss <= _sstack, "RAM overflow: .data+.bss collide with the stack")
}
