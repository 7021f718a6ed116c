#include "texture_blend.glsl"

// Defines: BLEND_PER_FRAGMENT (0 or 1), the head's blending path, so that reading this pass back
// tests the function the head uses. One fragment per texel: framebuffer row y = image row y.
uniform vec2 u_size;   // texture (width, height)

out vec4 f_colour;

void main() {
#if BLEND_PER_FRAGMENT
    // Texel centres at a 1:1 scale: level 0, no filtering weight on neighbours.
    f_colour = blended_sample(gl_FragCoord.xy / u_size);
#else
    f_colour = blended_texel(ivec2(gl_FragCoord.xy));
#endif
}
