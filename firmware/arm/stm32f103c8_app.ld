/* Memory layout of the application started by the bootloader: its 39 KB slot (pages 9..47), the journal, 20 KB SRAM. */

ENTRY(Reset_Handler)

MEMORY
{
  /* pages 0..7 the bootloader, page 8 the update record (docs/firmware-update.md); the slot
     begins with the 256 B header, the vector table follows at 0x08002500 */
  FLASH (rx)  : ORIGIN = 0x08002400, LENGTH = 39K
  STORAGE (r) : ORIGIN = 0x0800C000, LENGTH = 16K
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 20K - 16
}
_boot_mailbox = ORIGIN(RAM) + LENGTH(RAM);
_sstorage = ORIGIN(STORAGE);
_storage_bytes = LENGTH(STORAGE);
/* 1: started by the bootloader, so page 8 is its state page and the boot count is confirmed there
   (hal_stm32f103.cpp); the bare image's script says 0, its page 8 is code */
_app_after_boot = 1;

INCLUDE stm32f103c8_sections.ld

ASSERT(ADDR(.isr_vector) == ORIGIN(FLASH) + 256, "the vector table must follow the 256 B application header")
