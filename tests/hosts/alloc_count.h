/* An allocation counter for the C test hosts (fmi2_host.c, fmi3_host.c): the host defines
 * malloc, calloc, realloc and free itself and forwards them to the C library's, found with dlsym(RTLD_NEXT). An
 * executable's definitions come first in the global symbol scope, so the FMU's binary, loaded later with dlopen,
 * calls these too. Every call inside COUNTED(...) is counted: a call of the FMU that
 * is real-time safe counts none.
 *
 * Include it in exactly one translation unit, after `#define _GNU_SOURCE` (RTLD_NEXT) and before anything else.
 * Windows (mingw-w64 under wine): a DLL binds its C library at load time and cannot be interposed this way, so
 * the counter is not there (ALLOC_COUNTED 0) and COUNTED counts nothing.
 */
#ifndef RDOB_ALLOC_COUNT_H
#define RDOB_ALLOC_COUNT_H

#include <stddef.h>

typedef struct {
    long allocations; /* malloc, calloc, realloc */
    long frees;       /* free of a pointer that is not NULL */
} AllocCount;

static int alloc_counting = 0;
static AllocCount alloc_counted = {0, 0};

#ifdef _WIN32
#define ALLOC_COUNTED 0
#else
#define ALLOC_COUNTED 1
#include <dlfcn.h>
#include <string.h>

static void *(*real_malloc)(size_t) = NULL;
static void *(*real_calloc)(size_t, size_t) = NULL;
static void *(*real_realloc)(void *, size_t) = NULL;
static void (*real_free)(void *) = NULL;

/* dlsym itself may call calloc (its error buffer) before real_calloc is known: such early requests are served
 * from this arena and never given back. */
static _Alignas(16) unsigned char bootstrap[4096];
static size_t bootstrap_used = 0;
static int resolving = 0;

static void *bootstrap_alloc(size_t size) {
    size_t start = (bootstrap_used + 15) & ~(size_t)15;
    if (start + size > sizeof bootstrap) return NULL;
    bootstrap_used = start + size;
    memset(bootstrap + start, 0, size);
    return bootstrap + start;
}

static int in_bootstrap(const void *p) {
    return (const unsigned char *)p >= bootstrap && (const unsigned char *)p < bootstrap + sizeof bootstrap;
}

static void resolve(void) {
    if (real_free || resolving) return;
    resolving = 1;
    real_malloc = (void *(*)(size_t))dlsym(RTLD_NEXT, "malloc");
    real_calloc = (void *(*)(size_t, size_t))dlsym(RTLD_NEXT, "calloc");
    real_realloc = (void *(*)(void *, size_t))dlsym(RTLD_NEXT, "realloc");
    real_free = (void (*)(void *))dlsym(RTLD_NEXT, "free");
    resolving = 0;
}

void *malloc(size_t size) {
    resolve();
    if (!real_malloc) return bootstrap_alloc(size);
    if (alloc_counting) alloc_counted.allocations++;
    return real_malloc(size);
}

void *calloc(size_t n, size_t size) {
    resolve();
    if (!real_calloc) return n && size > (size_t)-1 / n ? NULL : bootstrap_alloc(n * size);
    if (alloc_counting) alloc_counted.allocations++;
    return real_calloc(n, size);
}

void *realloc(void *p, size_t size) {
    resolve();
    if (alloc_counting) alloc_counted.allocations++;
    if (in_bootstrap(p)) { /* moved out of the arena: the old bytes are copied, at most what is left of it */
        void *moved = malloc(size);
        size_t left = (size_t)(bootstrap + sizeof bootstrap - (unsigned char *)p);
        if (moved) memcpy(moved, p, size < left ? size : left);
        return moved;
    }
    return real_realloc ? real_realloc(p, size) : NULL;
}

void free(void *p) {
    if (!p || in_bootstrap(p)) return;
    resolve();
    if (alloc_counting) alloc_counted.frees++;
    real_free(p);
}
#endif

/* The counts from zero; counting stays as it was. */
static inline void alloc_count_reset(void) { alloc_counted.allocations = alloc_counted.frees = 0; }

/* Count the calls that follow (1) or not (0); the previous setting, for the host's own code in between (its
 * logger, which is the environment's, not the FMU's). */
static inline int alloc_count_set(int on) {
    int was = alloc_counting;
    alloc_counting = on && ALLOC_COUNTED;
    return was;
}

/* `call`, its allocations counted: the value of `call` (an FMI status). */
#define COUNTED(call) (alloc_count_set(1), counted_status = (int)(call), alloc_count_set(0), counted_status)
static int counted_status;

/* `call` counted as COUNTED does, its allocations added to the AllocCount `total` instead of the counts running
 * (the control calls, which allocate, amid a pass). */
#define COUNTED_APART(total, call) (alloc_apart_begin(), alloc_apart_end(&(total), COUNTED(call)))
static AllocCount alloc_running;
static inline void alloc_apart_begin(void) {
    alloc_running = alloc_counted;
    alloc_count_reset();
}
static inline int alloc_apart_end(AllocCount *total, int status) {
    total->allocations += alloc_counted.allocations, total->frees += alloc_counted.frees;
    alloc_counted = alloc_running;
    return status;
}

#endif
