# Source list and flags of the freestanding firmware core, shared by the host and the arm build.
file(GLOB_RECURSE FEEDER_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_LIST_DIR}/src/*.cpp)
set(FEEDER_CORE_FLAGS -fno-exceptions -fno-rtti -Wdouble-promotion -Werror=double-promotion
    -Wshadow -Wconversion -Wno-sign-conversion -Werror=float-conversion)
