/* esiac_replay.c: the runtime of @{name} replayed on recorded inputs (esiac_sym's verification;
 * generated, do not edit). Host: any C99 compiler. Cortex-M (ESIAC_PIL): files through semihosting, the
 * painted stack of @{p}step reported as PIL_STACK_step_BYTES. */
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include "@{name}_esiac.h"
#ifdef ESIAC_PIL
#include "pil.h"
#endif

typedef struct {
  int32_t op;
  @{rt} t, x[@{N}NX], yd[@{N}NYD];
} record;

static int get(void* dst, size_t size, FILE* f) { return fread(dst, 1, size, f) == size; }

int main(void) {  /* in.bin and out.bin of the working folder (the start-up code passes no arguments) */
  static @{p}config cfg;
  static @{p}ctx ctx;
  FILE* in = fopen("in.bin", "rb");
  FILE* out = fopen("out.bin", "wb");
  char magic[4];
  int32_t count, cbytes, i, st;
  record r;
#ifdef ESIAC_PIL
  uint32_t stack = 0;
#endif
  if (!in || !out) return 2;
  if (!get(magic, 4, in) || memcmp(magic, "ESRT", 4) != 0 || !get(&count, 4, in) || !get(&cbytes, 4, in) ||
      cbytes != (int32_t)sizeof cfg || !get(&cfg, sizeof cfg, in)) return 3;
  st = @{p}init(&ctx, &cfg);
  if (st != @{N}OK) {
    fwrite(&st, 4, 1, out);
    fclose(out);
    return 0;
  }
  for (i = 0; i < count; ++i) {
    @{rt} u[@{N}NU], J;
    uint32_t cycles;
    if (!get(&r.op, 4, in) || !get(&r.t, sizeof r.t, in) || !get(r.x, sizeof r.x, in) ||
        !get(r.yd, sizeof r.yd, in)) return 4;
    if (r.op == 2) { @{p}reset(&ctx); continue; }
    if (r.op == 3 || r.op == 4) { @{p}hold(&ctx, r.op == 3); continue; }
#ifdef ESIAC_PIL
    {
      uint32_t mark = pil_stack_mark();
      st = @{p}step(&ctx, r.t, r.x, r.op == 1 ? r.yd : NULL, u);
      mark = pil_stack_used_since(mark);
      if (mark > stack) stack = mark;
    }
#else
    st = @{p}step(&ctx, r.t, r.x, r.op == 1 ? r.yd : NULL, u);
#endif
    J = @{p}last_cost(&ctx);
    cycles = @{p}cycles(&ctx);
    fwrite(&st, 4, 1, out);
    fwrite(u, sizeof u, 1, out);
    fwrite(@{p}delta_hat(&ctx), sizeof(@{rt}) * @{N}NDELTA, 1, out);
    fwrite(&J, sizeof J, 1, out);
    fwrite(&cycles, 4, 1, out);
  }
  fclose(out);
  fclose(in);
#ifdef ESIAC_PIL
  printf("PIL_STACK_step_BYTES=%lu\n", (unsigned long)stack);
#endif
  return 0;
}
