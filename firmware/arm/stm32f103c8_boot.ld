/* Memory layout of the bootloader: pages 0..7 (8 KB, two write-protection groups), 20 KB SRAM. */

ENTRY(Reset_Handler)

MEMORY
{
  /* a bootloader that outgrows its 8 KB fails to link instead of reaching the update record */
  FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 8K
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 20K - 16
}
_boot_mailbox = ORIGIN(RAM) + LENGTH(RAM);

INCLUDE stm32f103c8_sections.ld
