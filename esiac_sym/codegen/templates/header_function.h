/* @{rule}
 * @{symbol} (role @{role}): @{summary}
 *
@{arguments}
 *   work     sz_arg @{sz_arg}, sz_res @{sz_res}, sz_iw @{sz_iw}, sz_w @{sz_w} (lengths of arg, res, iw, w)
 *   returns  0 on success. A NULL arg[i] reads as zeros; a NULL res[i] is not written.
 */
@{declarations}/* @{symbol} with plain arrays, each of the length above (a scalar too); work arrays on the stack. */
@{signature};

