/* pil.h - helpers provided by startup.c for programs run in the PIL harness */
#ifndef PIL_H
#define PIL_H
#include <stdint.h>

/* Painted-stack measurement.  Usage:
 *     uint32_t m = pil_stack_mark();  f();  used = pil_stack_used_since(m);
 * pil_stack_mark() records the deepest use so far, repaints the free stack
 * and returns the caller's SP; pil_stack_used_since() returns the bytes used
 * below that SP since then (a call's stack, since BL pushes nothing). */
uint32_t pil_stack_mark(void);
uint32_t pil_stack_used_since(uint32_t mark);
/* Whole-program high-water mark: bytes below the initial SP.  Printed by
 * startup.c after main() returns as PIL_STACK_TOTAL_BYTES=<n>. */
uint32_t pil_stack_used_total(void);

#endif
