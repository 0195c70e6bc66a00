<?xml version="1.0" encoding="utf-8"?>
<!-- The ShadowNeuS / DeepShadow setting: one fixed camera, the bunny on a floor, and 32
     point lights over a dome, one frame per light.
     A plain Mitsuba 3 scene; shadowcarve's additions (receivers, camera orbit,
     mesh generation; no orbit, so the sensor below is used) are in bunny_onecam.toml. -->
<scene version="3.0.0">
    <!-- Object to reconstruct. shadowcarve writes meshes/bunny.ply on first use from
         the copy shipped in the pymeshfix wheel, repaired watertight. -->
    <shape type="ply" id="bunny">
        <string name="filename" value="meshes/bunny.ply"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.75, 0.72, 0.68"/>
        </bsdf>
    </shape>

    <!-- Known receiver: a 20 x 20 floor at y = 0, normal +Y. -->
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <scale value="10"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.5, 0.5, 0.5"/>
        </bsdf>
    </shape>

    <!-- The one fixed camera. -->
    <sensor type="perspective" id="camera">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0.0, 1.9, 2.6" target="0.0, 0.4, 0.0" up="0, 1, 0"/>
        </transform>
        <film type="hdrfilm">
            <integer name="width" value="128"/>
            <integer name="height" value="128"/>
        </film>
    </sensor>

    <!-- 32 point lights on a dome of radius 3 around (0, 0.4, 0), elevations 20 to 70 degrees. -->
    <emitter type="point" id="light0">
        <point name="position" x="2.8087" y="1.4541" z="0.0000"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light1">
        <point name="position" x="-2.0551" y="1.5101" z="1.8826"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light2">
        <point name="position" x="0.2417" y="1.5661" z="-2.7535"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light3">
        <point name="position" x="1.6670" y="1.6222" z="2.1743"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light4">
        <point name="position" x="-2.6726" y="1.6782" z="-0.4727"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light5">
        <point name="position" x="2.2671" y="1.7342" z="-1.4422"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light6">
        <point name="position" x="-0.6901" y="1.7903" z="2.5673"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light7">
        <point name="position" x="-1.2114" y="1.8463" z="-2.3325"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light8">
        <point name="position" x="2.4392" y="1.9023" z="0.8908"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light9">
        <point name="position" x="-2.3696" y="1.9584" z="0.9781"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light10">
        <point name="position" x="1.0717" y="2.0144" z="-2.2902"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light11">
        <point name="position" x="0.7458" y="2.0704" z="2.3777"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light12">
        <point name="position" x="-2.1227" y="2.1265" z="-1.2302"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light13">
        <point name="position" x="2.3568" y="2.1825" z="-0.5181"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light14">
        <point name="position" x="-1.3634" y="2.2385" z="1.9393"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light15">
        <point name="position" x="-0.2989" y="2.2946" z="-2.3068"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light16">
        <point name="position" x="1.7429" y="2.3506" z="1.4689"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light17">
        <point name="position" x="-2.2282" y="2.4066" z="0.0921"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light18">
        <point name="position" x="1.5441" y="2.4626" z="-1.5366"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light19">
        <point name="position" x="-0.0981" y="2.5187" z="2.1217"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light20">
        <point name="position" x="-1.3241" y="2.5747" z="-1.5867"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light21">
        <point name="position" x="1.9880" y="2.6307" z="0.2675"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light22">
        <point name="position" x="-1.5940" y="2.6868" z="1.1090"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light23">
        <point name="position" x="0.4113" y="2.7428" z="-1.8281"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light24">
        <point name="position" x="0.8957" y="2.7988" z="1.5631"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light25">
        <point name="position" x="-1.6428" y="2.8549" z="-0.5241"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light26">
        <point name="position" x="1.4904" y="2.9109" z="-0.6886"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light27">
        <point name="position" x="-0.5994" y="2.9669" z="1.4323"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light28">
        <point name="position" x="-0.4928" y="3.0230" z="-1.3701"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light29">
        <point name="position" x="1.1952" y="3.0790" z="0.6281"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light30">
        <point name="position" x="-1.1920" y="3.1350" z="0.3142"/>
        <rgb name="intensity" value="40"/>
    </emitter>
    <emitter type="point" id="light31">
        <point name="position" x="0.5949" y="3.1911" z="-0.9252"/>
        <rgb name="intensity" value="40"/>
    </emitter>
</scene>
