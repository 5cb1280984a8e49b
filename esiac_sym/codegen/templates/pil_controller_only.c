#include <stdio.h>
#include "@{name}_esiac.h"
/* the bare controller at the replay's states, the estimate zero */
__attribute__((noinline)) int esiac_bare(const @{rt}* t, const @{rt}* x, @{rt}* yd, const @{rt}* d, @{rt}* u) {
  volatile int st;  /* not a tail call: the controller's own calls are counted too */
  @{ref}
  st = @{name}_controller_eval(x, yd, d, u);
  return st;
}

int main(void) {
  FILE* in = fopen("in.bin", "rb");
  char head[12];
  static @{name}_esiac_config cfg;
  @{rt} t[1], x[@{N}NX], yd[@{N}NYD], d[@{N}NDELTA] = {0}, u[@{N}NU];
  int32_t op, count, i, st = 0;
  if (!in || fread(head, 1, 12, in) != 12 || fread(&cfg, sizeof cfg, 1, in) != 1) return 3;
  count = *(int32_t*)(void*)(head + 4);
  for (i = 0; i < count; ++i) {
    if (fread(&op, 4, 1, in) != 1 || fread(t, sizeof t, 1, in) != 1 || fread(x, sizeof x, 1, in) != 1 ||
        fread(yd, sizeof yd, 1, in) != 1) return 4;
    st |= esiac_bare(t, x, yd, d, u);
  }
  return st ? 1 : 0;
}
