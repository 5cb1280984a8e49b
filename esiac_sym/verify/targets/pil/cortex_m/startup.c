/* startup.c - minimal start-up for QEMU mps2-an386 (Cortex-M4F) with ARM
 * semihosting via newlib's librdimon.  Build with -nostartfiles and
 * --specs=rdimon.specs (or -lrdimon); link with link.ld. */
#include <stdint.h>
#include <stdlib.h>
#include <stdio.h>
#include <unistd.h>
#include <errno.h>
#include "pil.h"

#define STACK_PATTERN 0xA5A5A5A5u

extern uint32_t _sidata[], _sdata[], _edata[], _sbss[], _ebss[];
extern uint32_t _sstack[], _estack[];
extern char end[], __heap_limit[];
extern int main(void);
extern void initialise_monitor_handles(void);
extern void __libc_init_array(void);

void Reset_Handler(void) __attribute__((noreturn));
void Fault_Handler(void) __attribute__((noreturn));

/* Raw semihosting call (BKPT 0xAB on M-profile). */
static int sh_call(int op, const void *arg)
{
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

/* SYS_EXIT_EXTENDED(ADP_Stopped_ApplicationExit, code): QEMU exits with code */
static void __attribute__((noreturn)) sh_exit(int code)
{
    const uint32_t blk[2] = { 0x20026u, (uint32_t)code };
    sh_call(0x20, blk);
    for (;;) { }
}

/* Everything not handled: report and stop with status 250. */
void Fault_Handler(void)
{
    sh_call(0x04, "PIL: fault/unexpected exception\n"); /* SYS_WRITE0 */
    sh_exit(250);
}

__attribute__((section(".isr_vector"), used))
static void (*const vectors[16])(void) = {
    (void (*)(void))_estack, Reset_Handler,
    Fault_Handler, Fault_Handler, Fault_Handler, Fault_Handler, Fault_Handler,
    0, 0, 0, 0,
    Fault_Handler, Fault_Handler, 0, Fault_Handler, Fault_Handler,
};

/* Stack painting.  The free stack [_sstack, SP) is filled with
 * STACK_PATTERN; the first word from the bottom that no longer holds it is the
 * deepest point reached.  Both helpers are naked (they must not use the stack
 * they are painting) and work at any -O level. */
char *pil_stack_deepest = (char *)_estack;   /* deepest address seen so far */

/* Reset time: paint [_sstack, SP). */
__attribute__((naked)) static void stack_paint_all(void)
{
    __asm__ volatile(
        "mov   r0, sp\n"
        "movw  r1, #:lower16:_sstack\n"
        "movt  r1, #:upper16:_sstack\n"
        "movw  r2, #0xA5A5\n"
        "movt  r2, #0xA5A5\n"
        "1: cmp r1, r0\n"
        "bhs   2f\n"
        "str   r2, [r1], #4\n"
        "b     1b\n"
        "2: bx lr\n");
}

/* Record the deepest use so far, repaint what was used, return SP. */
__attribute__((naked)) uint32_t pil_stack_mark(void)
{
    __asm__ volatile(
        "mov   r0, sp\n"
        "movw  r1, #:lower16:_sstack\n"
        "movt  r1, #:upper16:_sstack\n"
        "movw  r2, #0xA5A5\n"
        "movt  r2, #0xA5A5\n"
        "1: cmp r1, r0\n"               /* scan up while painted */
        "bhs   2f\n"
        "ldr   r3, [r1]\n"
        "cmp   r3, r2\n"
        "bne   2f\n"
        "adds  r1, #4\n"
        "b     1b\n"
        "2: movw r3, #:lower16:pil_stack_deepest\n"
        "movt  r3, #:upper16:pil_stack_deepest\n"
        "ldr   r12, [r3]\n"
        "cmp   r1, r12\n"
        "it    lo\n"
        "strlo r1, [r3]\n"
        "3: cmp r1, r0\n"               /* repaint [r1, SP) */
        "bhs   4f\n"
        "str   r2, [r1], #4\n"
        "b     3b\n"
        "4: bx lr\n");
}

static char *stack_scan(void)
{
    const uint32_t *p = _sstack;
    while (p < _estack && *p == STACK_PATTERN)
        ++p;
    if ((char *)p < pil_stack_deepest)
        pil_stack_deepest = (char *)p;
    return (char *)p;
}

uint32_t pil_stack_used_since(uint32_t mark)
{
    uint32_t p = (uint32_t)stack_scan();
    return p < mark ? mark - p : 0;
}

uint32_t pil_stack_used_total(void)
{
    (void)stack_scan();
    return (uint32_t)((char *)_estack - pil_stack_deepest);
}

/* Heap bounded by the linker script (newlib rdimon's _sbrk only checks SP). */
void *_sbrk(ptrdiff_t incr)
{
    static char *brk = end;
    char *prev = brk;
    if (incr > __heap_limit - brk || incr < end - brk) {
        errno = ENOMEM;
        return (void *)-1;
    }
    brk += incr;
    return prev;
}

void _init(void) { }
void _fini(void) { }

static void put_line(const char *tag, uint32_t v)
{
    char buf[48], *q = buf + sizeof buf;
    *--q = '\n';
    do { *--q = (char)('0' + v % 10u); v /= 10u; } while (v);
    for (const char *t = tag + __builtin_strlen(tag); t > tag; )
        *--q = *--t;
    write(1, q, (size_t)(buf + sizeof buf - q));
}

void Reset_Handler(void)
{
    /* FPU first: CP10/CP11 full access, before any float instruction. */
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    __asm__ volatile("dsb\n isb" ::: "memory");

    for (uint32_t *s = _sidata, *d = _sdata; d < _edata; )
        *d++ = *s++;
    for (uint32_t *d = _sbss; d < _ebss; )
        *d++ = 0;
    stack_paint_all();

    initialise_monitor_handles();
    __libc_init_array();
    int rc = main();
    fflush(stdout);
    put_line("PIL_STACK_TOTAL_BYTES=", pil_stack_used_total());
    exit(rc);          /* flushes/closes files; rdimon _exit uses SYS_EXIT_EXTENDED */
}
