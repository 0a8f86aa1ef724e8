/* SITL board, hal/storage.h: slots in memory, or in files <dir>/slot<k>.bin written to a temporary
 * file and renamed over the old one, so a crash during save keeps the previous block. */
#include "hal/storage.h"

#include <stdio.h>
#include <string.h>

#include "sitl_state.h"

static void slot_path(hal_storage_slot_t slot, char *out, size_t max, const char *suffix)
{
    snprintf(out, max, "%s/slot%d.bin%s", sitl.storage_dir, (int)slot, suffix);
}

bool hal_storage_load(hal_storage_slot_t slot, void *buf, size_t len)
{
    if (slot >= HAL_STORAGE_SLOTS) return false;
    memset(buf, 0, len);
    if (sitl.storage_dir[0] == '\0') {
        if (sitl.storage_len[slot] == 0) return false;
        size_t n = len < sitl.storage_len[slot] ? len : sitl.storage_len[slot];
        memcpy(buf, sitl.storage[slot], n);
        return true;
    }
    char path[sizeof sitl.storage_dir + 32];
    slot_path(slot, path, sizeof path, "");
    FILE *f = fopen(path, "rb");
    if (f == NULL) return false;
    size_t n = fread(buf, 1, len < HAL_STORAGE_SLOT_SIZE ? len : HAL_STORAGE_SLOT_SIZE, f);
    fclose(f);
    return n > 0;
}

bool hal_storage_save(hal_storage_slot_t slot, const void *buf, size_t len)
{
    if (slot >= HAL_STORAGE_SLOTS || len > HAL_STORAGE_SLOT_SIZE) return false;
    if (sitl.storage_dir[0] == '\0') {
        memcpy(sitl.storage[slot], buf, len);
        sitl.storage_len[slot] = len;
        return true;
    }
    char tmp[sizeof sitl.storage_dir + 32], path[sizeof sitl.storage_dir + 32];
    slot_path(slot, tmp, sizeof tmp, ".tmp");
    slot_path(slot, path, sizeof path, "");
    FILE *f = fopen(tmp, "wb");
    if (f == NULL) return false;
    bool ok = fwrite(buf, 1, len, f) == len;
    ok = (fclose(f) == 0) && ok;
    return ok && rename(tmp, path) == 0;
}
