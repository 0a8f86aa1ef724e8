/* SITL board, hal/rotors.h: commands clamped to [-1, 1] (NaN -> 0), read by the airframe model. */
#include "hal/rotors.h"

#include "sitl_state.h"

void hal_rotors_write(const float cmd[HAL_ROTOR_COUNT])
{
    for (int i = 0; i < HAL_ROTOR_COUNT; i++) {
        float c = cmd[i];
        sitl.rotors[i] = c > 1.0f ? 1.0f : (c < -1.0f ? -1.0f : (c == c ? c : 0.0f));
    }
}
