/* Sections of every STM32F103C8 image (board, PIL, bootloader, application after the bootloader): INCLUDEd after MEMORY. */

/* Reserved as its own section so the size report and check_elf.sh count it as static RAM. The
   PIL run measures the high-water mark (fill pattern): about 2 KB at boot, so 3 KB leaves room. */
__stack_size = 3K;

SECTIONS
{
  /* An application started by the bootloader begins with its 256 B header (feeder/boot/update.hpp,
     firmware/arm/app_header.cpp); the other images have no such input and the section vanishes. */
  .app_header :
  {
    KEEP(*(.app_header))
  } > FLASH

  /* The core fetches SP and the reset vector from the start of flash (or from VTOR, which the
     bootloader points at the application's): first, on the 256 B boundary VTOR needs. */
  .isr_vector : ALIGN(256)
  {
    . = ALIGN(4);
    KEEP(*(.isr_vector))
    . = ALIGN(4);
  } > FLASH

  .text :
  {
    . = ALIGN(4);
    *(.text .text.* .gnu.linkonce.t.*)
    *(.glue_7) *(.glue_7t) *(.vfp11_veneer) *(.v4_bx)
    . = ALIGN(4);
  } > FLASH

  .rodata :
  {
    . = ALIGN(4);
    *(.rodata .rodata.* .gnu.linkonce.r.*)
    . = ALIGN(4);
  } > FLASH

  /* libgcc objects carry unwind tables even though we build without exceptions; keep them
     placed (not orphaned) so the image layout stays predictable. */
  .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH
  .ARM.exidx :
  {
    __exidx_start = .;
    *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    __exidx_end = .;
  } > FLASH

  /* Static constructors, run by Reset_Handler itself (-nostartfiles: no crt0/__libc_init_array).
     preinit_array goes first in the same span so one loop runs both in the order the ABI wants. */
  .init_array : ALIGN(4)
  {
    __init_array_start = .;
    KEEP(*(.preinit_array))
    KEEP(*(SORT(.init_array.*)))
    KEEP(*(.init_array))
    __init_array_end = .;
    . = ALIGN(4);
  } > FLASH

  /* The stack at the bottom of RAM, growing down towards 0x20000000: an overflow runs into
     unmapped memory and faults (the F103 has no MPU) instead of silently overwriting .bss.
     8-byte aligned top, as AAPCS requires. No heap and no `end` symbol. */
  .stack (NOLOAD) :
  {
    _sstack = .;
    . = . + __stack_size;
    . = ALIGN(8);
    _estack = .;
  } > RAM

  /* Initial values of .data live in flash and are copied to RAM at reset. */
  _sidata = LOADADDR(.data);

  /* ALIGN(4) on the section itself so _sidata (its load address) and _sdata share the same
     alignment: Reset_Handler copies word by word. */
  .data : ALIGN(4)
  {
    _sdata = .;
    *(.data .data.* .gnu.linkonce.d.*)
    . = ALIGN(4);
    _edata = .;
  } > RAM AT > FLASH

  .bss (NOLOAD) : ALIGN(4)
  {
    _sbss = .;
    *(.bss .bss.* .gnu.linkonce.b.*)
    *(COMMON)
    . = ALIGN(4);
    _ebss = .;
  } > RAM


  /* main() never returns, so static destructors would never run: drop them. */
  /DISCARD/ :
  {
    *(.fini_array*) *(.dtors*)
  }

  .ARM.attributes 0 : { *(.ARM.attributes) }
}

ASSERT(_ebss <= ORIGIN(RAM) + LENGTH(RAM), "static RAM + stack exceed 20 KB")
