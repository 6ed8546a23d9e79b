// memcpy, memmove, memset and memcmp for the firmware images, in place of newlib's (648 B for the first three).
//
// newlib-nano's are unrolled for speed (memcpy 236 B, memmove 252 B, memset 160 B). The firmware
// copies small things (a journal record, a frame, a config image of a few hundred bytes), so a
// word loop when both ends are aligned and a byte loop otherwise is as fast where it matters and
// a fifth of the size. Compiled without LTO and without loop-to-call rewriting (CMakeLists.txt):
// GCC must not turn these loops back into calls to themselves, and the calls it emits after
// link-time optimisation must find real definitions.
#include <stddef.h>
#include <stdint.h>

namespace {

using Word = uint32_t;
// May alias anything, as the C library's own accesses may.
using AliasWord = __attribute__((may_alias)) Word;

bool word_aligned(uintptr_t a) { return (a & (sizeof(Word) - 1)) == 0; }

}  // namespace

extern "C" {

void* memcpy(void* __restrict dst, const void* __restrict src, size_t n) {
    auto* d = static_cast<unsigned char*>(dst);
    const auto* s = static_cast<const unsigned char*>(src);
    if (word_aligned(reinterpret_cast<uintptr_t>(d) | reinterpret_cast<uintptr_t>(s))) {
        for (; n >= sizeof(Word); n -= sizeof(Word), d += sizeof(Word), s += sizeof(Word)) {
            *reinterpret_cast<AliasWord*>(d) = *reinterpret_cast<const AliasWord*>(s);
        }
    }
    while (n-- > 0) *d++ = *s++;
    return dst;
}

void* memmove(void* dst, const void* src, size_t n) {
    auto* d = static_cast<unsigned char*>(dst);
    const auto* s = static_cast<const unsigned char*>(src);
    if (d <= s || d >= s + n) return memcpy(dst, src, n);  // no overlap that a forward copy breaks
    while (n-- > 0) d[n] = s[n];                           // overlapping, destination above: backwards
    return dst;
}

void* memset(void* dst, int c, size_t n) {
    auto* d = static_cast<unsigned char*>(dst);
    const auto b = static_cast<unsigned char>(c);
    if (word_aligned(reinterpret_cast<uintptr_t>(d))) {
        const Word w = 0x01010101u * b;
        for (; n >= sizeof(Word); n -= sizeof(Word), d += sizeof(Word)) *reinterpret_cast<AliasWord*>(d) = w;
    }
    while (n-- > 0) *d++ = b;
    return dst;
}

int memcmp(const void* a, const void* b, size_t n) {
    const auto* p = static_cast<const unsigned char*>(a);
    const auto* q = static_cast<const unsigned char*>(b);
    for (; n > 0; --n, ++p, ++q) {
        if (*p != *q) return *p < *q ? -1 : 1;
    }
    return 0;
}

}  // extern "C"
