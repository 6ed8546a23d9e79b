# CMake toolchain for the STM32F103C8 (Cortex-M3, soft float) with arm-none-eabi-gcc and newlib-nano.
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)

set(CMAKE_C_COMPILER arm-none-eabi-gcc)
set(CMAKE_CXX_COMPILER arm-none-eabi-g++)
set(CMAKE_ASM_COMPILER arm-none-eabi-gcc)
set(CMAKE_OBJCOPY arm-none-eabi-objcopy CACHE FILEPATH "objcopy for the firmware image")
set(CMAKE_SIZE arm-none-eabi-size CACHE FILEPATH "size for the firmware report")
set(CMAKE_NM arm-none-eabi-nm CACHE FILEPATH "nm for symbol checks")

# A bare-metal link cannot run a test executable; compile-checking into a library is enough.
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)

set(FEEDER_ARM_CPU_FLAGS "-mcpu=cortex-m3 -mthumb -mfloat-abi=soft")
# Sections per function/object so --gc-sections can drop what main() never reaches.
set(CMAKE_C_FLAGS_INIT "${FEEDER_ARM_CPU_FLAGS} -ffunction-sections -fdata-sections")
# No exceptions/RTTI (no unwinder, no typeinfo), no guard locks for local statics (single
# thread, no libstdc++ guard code) and no atexit registration (main never returns).
set(CMAKE_CXX_FLAGS_INIT "${FEEDER_ARM_CPU_FLAGS} -ffunction-sections -fdata-sections -fno-exceptions -fno-rtti -fno-threadsafe-statics -fno-use-cxa-atexit")
set(CMAKE_ASM_FLAGS_INIT "${FEEDER_ARM_CPU_FLAGS}")
# Our own startup code and linker script replace crt0; nosys stubs the syscalls newlib expects.
set(CMAKE_EXE_LINKER_FLAGS_INIT "${FEEDER_ARM_CPU_FLAGS} --specs=nano.specs --specs=nosys.specs -nostartfiles -Wl,--gc-sections")

# Look for libraries/headers only in the cross environment, programs only on the host.
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)
