/* Memory layout of the STM32F103C8: 48 KB image + 16 KB flash journal, 20 KB SRAM, fixed stack, no heap. */

ENTRY(Reset_Handler)

MEMORY
{
  /* the image budget: an image that outgrows it fails to link */
  FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 48K
  /* pages 48..63: the flash journal (configuration, dose journal, boot count); never linked into.
     hal::kStoragePages and the board's journal base follow this. */
  STORAGE (r) : ORIGIN = 0x0800C000, LENGTH = 16K
  /* the top 16 B are the bootloader's mailbox (feeder/boot/mailbox.hpp), never linked into */
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 20K - 16
}
_boot_mailbox = ORIGIN(RAM) + LENGTH(RAM);
_sstorage = ORIGIN(STORAGE);
_storage_bytes = LENGTH(STORAGE);
/* 0: no bootloader below this image (stm32f103c8_app.ld says 1); page 8 is this image's code */
_app_after_boot = 0;

INCLUDE stm32f103c8_sections.ld
