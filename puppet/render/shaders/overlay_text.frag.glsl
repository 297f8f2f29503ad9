#version 330 core
uniform sampler2D tex;
uniform vec4 color;
in vec2 uv;
out vec4 frag;
void main() { frag = vec4(color.rgb, color.a * texture(tex, uv).r); }
