@{signature} {
  const @{rt}* arg[@{s}_SZ_ARG];
  @{rt}* res[@{s}_SZ_RES];
  @{name}_int iw[@{s}_SZ_IW > 0 ? @{s}_SZ_IW : 1];
  @{rt} w[@{s}_SZ_W > 0 ? @{s}_SZ_W : 1];
@{assign}  return @{s}(arg, res, iw, w, 0);
}
